"""visionsync: vision-in-the-loop studies of synchronized dual-arm robot control."""

__version__ = "0.1.0"
