"""gmnn: Graph Mixer Neural Networks for per-event segmentation of event-camera streams."""

__version__ = "0.1.0"
