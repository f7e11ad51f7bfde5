# Store room: metal shelving rows, pallets, cardboard stacks, crates, pillars
# Drawn by worlds/make_worlds.py; colours are the paper's palette (see worlds/README.md).
image: warehouse.png
resolution: 0.05
origin: [0.0, 0.0, 0.0]
start: [1.5, 1.5, 0.0]
description: "Store room: metal shelving rows, pallets, cardboard stacks, crates, pillars"
objects:
  - {name: window, box: [6.00, 11.50, 9.00, 11.65], size: 1.4}
  - {name: shelf-1, box: [3.00, 3.50, 12.00, 4.00], size: 1.35}
  - {name: shelf-2, box: [3.00, 6.00, 12.00, 6.50], size: 1.35}
  - {name: shelf-3, box: [3.00, 8.50, 12.00, 9.00], size: 1.35}
  - {name: box-hidden, box: [12.00, 8.50, 12.30, 9.00], size: 0.75}
  - {name: pallet-1, box: [13.30, 1.50, 14.50, 2.70], size: 1.1}
  - {name: pallet-2, box: [1.00, 9.50, 2.20, 10.70], size: 1.1}
  - {name: stack, box: [13.50, 9.80, 14.40, 10.70], size: 1.3}
  - {name: crate-1, box: [7.00, 1.00, 7.60, 1.60], size: 0.8}
  - {name: crate-2, box: [1.00, 5.00, 1.60, 5.60], size: 0.8}
