"""Colours and names the report's pictures, 3D view and pages share (no plotting imports here)."""

#: region colours (region id modulo their count), shared with the 3D view
REGION_COLOURS = ("#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860", "#da8bc3", "#8c8c8c",
                  "#ccb974", "#64b5cd", "#a6bddb", "#fdbf6f", "#b2df8a", "#fb9a99", "#cab2d6", "#d9b38c",
                  "#f4c2e1", "#c7c7c7", "#e6e29a", "#a8dde9")
#: the three paths' colours in the axis and bar charts
PATH_COLOURS = {"region": "#1f5fa8", "isoplanar_x": "#d9822b", "isoplanar_y": "#6a9f3a"}
PATH_LABELS = {"region": "region path", "isoplanar_x": "iso-planar X", "isoplanar_y": "iso-planar Y"}

__all__ = ["PATH_COLOURS", "PATH_LABELS", "REGION_COLOURS"]
