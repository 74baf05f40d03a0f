"""LbW Lab: Learning by Watching on a fast 2D multi-agent driving simulator."""

__version__ = "0.1.0"
