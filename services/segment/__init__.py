"""Segment service: language-prompted instance segmentation of RGB-D frames (see core.py).

Importing this package does no work; ``python -m services.segment.server`` starts the service.
"""
