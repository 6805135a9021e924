"""Views of a run for people: Foxglove messages derived from the traffic, and the live server."""
