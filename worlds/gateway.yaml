# Building gateway after the paper's Section VI-B: metal doors, plastic trash bins, wooden cabinets, a cardboard box, concrete walls
# Drawn by worlds/make_worlds.py; colours are the paper's palette (see worlds/README.md).
image: gateway.png
resolution: 0.05
origin: [0.0, 0.0, 0.0]
start: [2.0, 1.6, 0.0]
description: "Building gateway after the paper's Section VI-B: metal doors, plastic trash bins, wooden cabinets, a cardboard box, concrete walls"
objects:
  - {name: doors-main, box: [5.00, 9.00, 7.00, 9.15], size: 1.4}
  - {name: door-side, box: [11.50, 2.50, 11.65, 3.70], size: 1.4}
  - {name: door-lobby, box: [0.35, 6.50, 0.50, 7.50], size: 1.4}
  - {name: bin-1, box: [1.70, 8.10, 2.30, 8.70], size: 0.9}
  - {name: bin-2, box: [9.70, 0.90, 10.30, 1.50], size: 0.9}
  - {name: cabinet-1, box: [0.50, 2.00, 1.10, 3.60], size: 1.3}
  - {name: cabinet-2, box: [6.00, 0.50, 7.60, 1.00], size: 1.3}
  - {name: box, box: [8.50, 6.60, 9.10, 7.20], size: 1.0}
