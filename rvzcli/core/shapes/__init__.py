"""Obstacle shapes: one file each (sphere.py, cylinder.py, box.py) with its signed distance function
and its gradient, compiled; `row.py` lays an obstacle out as one engine row, `surface.py` picks the
shape's function by the row's shape code."""
