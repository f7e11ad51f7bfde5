# Test room: hardboard walls, a metal cabinet, a flush wooden door
# Drawn by worlds/make_worlds.py; colours are the paper's palette (see worlds/README.md).
image: small.png
resolution: 0.05
origin: [0.0, 0.0, 0.0]
start: [1.2, 1.5, 0.0]
description: "Test room: hardboard walls, a metal cabinet, a flush wooden door"
objects:
  - {name: cabinet, box: [2.20, 2.30, 3.40, 3.00], size: 1.2}
  - {name: door, box: [3.50, 0.35, 4.70, 0.50], size: 1.4}
