"""Errors a process reports to its user in one line (the CLI prints them without a traceback)."""
from __future__ import annotations


class EndpointError(RuntimeError):
    """A network endpoint this process must open could not be opened (a port another program holds, an
    address this machine does not have): the message names the endpoint, what it is for, and how to move it."""
