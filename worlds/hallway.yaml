# Indoor hallway after the paper's Section VI-A: doors (two flush with the wall), metal cabinets, a cylinder, a wooden frame, a concrete wall, an unreachable box
# Drawn by worlds/make_worlds.py; colours are the paper's palette (see worlds/README.md).
image: hallway.png
resolution: 0.05
origin: [0.0, 0.0, 0.0]
start: [1.5, 2.2, 0.0]
description: "Indoor hallway after the paper's Section VI-A: doors (two flush with the wall), metal cabinets, a cylinder, a wooden frame, a concrete wall, an unreachable box"
objects:
  - {name: door-flush-1, box: [3.00, 4.00, 4.00, 4.15], size: 1.4}
  - {name: door-flush-2, box: [11.00, 4.00, 12.00, 4.15], size: 1.4}
  - {name: door-metal, box: [15.00, 0.35, 16.00, 0.50], size: 1.35}
  - {name: door-recessed, box: [7.00, 4.40, 8.20, 4.55], size: 1.4}
  - {name: cabinet-1, box: [5.50, 0.50, 6.50, 1.50], size: 1.2}
  - {name: box-unreachable, box: [6.50, 0.50, 6.75, 0.75], size: 0.75}
  - {name: cylinder, box: [9.32, 2.92, 9.68, 3.28], size: 0.7}
  - {name: frame, box: [14.00, 3.80, 15.50, 4.00], size: 1.0}
  - {name: cabinet-2, box: [17.00, 3.45, 18.00, 4.00], size: 1.2}
