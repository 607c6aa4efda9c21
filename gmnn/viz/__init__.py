"""Pictures of segmented event streams: PNG projections, GIF animations, 3-D HTML views.

``plot_window`` (x–y and x–t, prediction beside truth), ``animate`` (GIF over time) and
``html_3d`` (self-contained interactive (x, y, t) view) share one class palette and one
colour per instance id (:mod:`gmnn.viz.colors`). matplotlib is imported only when a picture is drawn.
"""

from gmnn.viz.animation import animate
from gmnn.viz.colors import class_names, instance_colors, label_colors, legend_entries, palette
from gmnn.viz.html3d import html_3d
from gmnn.viz.images import plot_window

__all__ = ["plot_window", "animate", "html_3d", "palette", "label_colors", "instance_colors", "legend_entries", "class_names"]
