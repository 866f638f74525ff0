# SHREC'11 non-rigid (600 watertight meshes, 30 classes x 20, ~9.5k vertices) from the shared research data,
# assembled by ../shared/tools/get_shrec11.sh (see README); never copied into this repository.
dataset: ../../data/SHREC11
published: shrec11
workdir: ../runs/shrec11
jobs: 2
labels:
  cla: ../../data/SHREC11/test.cla
