"""scgrasp: single-view shape completion for robotic grasping in clutter.

The shared package: generated API code (``scgrasp.api``), value types, server plumbing,
the object families and the object-folder loader, and geometry helpers used by more than
one service. Services import this package and never each other.
"""

__version__ = "0.1.0"
