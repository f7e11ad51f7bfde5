# Two offices off a corridor: glass partition, desks, filing cabinet, chair, boxes
# Drawn by worlds/make_worlds.py; colours are the paper's palette (see worlds/README.md).
image: office.png
resolution: 0.05
origin: [0.0, 0.0, 0.0]
start: [2.0, 1.4, 0.0]
description: "Two offices off a corridor: glass partition, desks, filing cabinet, chair, boxes"
objects:
  - {name: partition, box: [7.00, 5.00, 7.15, 8.50], size: 1.35}
  - {name: door-south, box: [5.00, 0.35, 6.00, 0.50], size: 1.4}
  - {name: door-east, box: [13.50, 1.00, 13.65, 2.00], size: 1.4}
  - {name: desk-1, box: [2.00, 6.50, 4.00, 7.30], size: 1.2}
  - {name: filing-cabinet, box: [0.50, 4.00, 1.00, 5.00], size: 1.1}
  - {name: desk-2, box: [10.00, 6.80, 12.00, 7.60], size: 1.2}
  - {name: chair, box: [8.75, 4.25, 9.25, 4.75], size: 0.8}
  - {name: box-1, box: [12.60, 3.00, 13.50, 3.60], size: 0.9}
  - {name: box-2, box: [12.90, 3.60, 13.50, 4.10], size: 0.7}
