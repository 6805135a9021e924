"""The process runtime under the agent and world processes: Zenoh sessions, the inbox, liveliness (roster),
lifecycle, security, health sampling and link emulation. Depends on protocol/ only."""
