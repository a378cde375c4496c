# The paper's 'irregular' map (Guo et al., ICRA 2023), from shared/reference/paper_maps.yaml.
# Coordinates are cells of the paper's 50x50 grid world; edge lengths are corridor steps.
name: irregular
# 34 nodes, 20 patrol nodes, 14 waypoints; 39 corridor edges
paper_robots: 4
nodes:
  0: [6, 0]
  1: [20, 0]
  2: [28, 0]
  3: [37, 0]
  4: {xy: [46, 0], patrol: false}
  5: [8, 15]
  6: [13, 12]
  7: {xy: [20, 12], patrol: false}
  8: [32, 10]
  9: {xy: [37, 10], patrol: false}
  10: {xy: [4, 25], patrol: false}
  11: {xy: [8, 25], patrol: false}
  12: [13, 25]
  13: {xy: [19, 25], patrol: false}
  14: {xy: [19, 21], patrol: false}
  15: [28, 21]
  16: [38, 21]
  17: [46, 21]
  18: [46, 30]
  19: [38, 30]
  20: [35, 32]
  21: {xy: [29, 32], patrol: false}
  22: {xy: [35, 25], patrol: false}
  23: [22, 25]
  24: {xy: [22, 32], patrol: false}
  25: {xy: [9, 32], patrol: false}
  26: {xy: [0, 32], patrol: false}
  27: [4, 32]
  28: [0, 40]
  29: [9, 42]
  30: [19, 40]
  31: [29, 40]
  32: {xy: [38, 40], patrol: false}
  33: {xy: [46, 40], patrol: false}
edges:
  - [0, 1, 14]
  - [1, 2, 8]
  - [1, 7, 12]
  - [2, 3, 9]
  - [2, 15, 21]
  - [3, 4, 9]
  - [3, 9, 10]
  - [4, 17, 21]
  - [5, 11, 10]
  - [6, 7, 7]
  - [6, 12, 13]
  - [8, 9, 5]
  - [10, 11, 4]
  - [10, 27, 7]
  - [11, 12, 5]
  - [12, 13, 6]
  - [13, 14, 4]
  - [13, 30, 15]
  - [14, 15, 9]
  - [15, 16, 10]
  - [16, 17, 8]
  - [16, 19, 9]
  - [17, 18, 9]
  - [18, 19, 8]
  - [18, 33, 10]
  - [19, 32, 10]
  - [20, 21, 6]
  - [20, 22, 7]
  - [21, 24, 7]
  - [21, 31, 8]
  - [22, 23, 13]
  - [23, 24, 7]
  - [25, 27, 5]
  - [25, 29, 10]
  - [26, 27, 4]
  - [26, 28, 8]
  - [30, 31, 10]
  - [31, 32, 9]
  - [32, 33, 8]
