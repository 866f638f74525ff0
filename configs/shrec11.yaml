# SHREC'11 non-rigid (600 watertight meshes, 30 classes x 20, ~9.5k vertices) from the shared research data,
# assembled by ../shared/tools/get_shrec11.sh (see README); never copied into this repository.
dataset: ../../data/SHREC11
published: shrec11
workdir: ../runs/shrec11
jobs: 2
labels:
  cla: ../../data/SHREC11/test.cla
keypoints:
  # No keypoint PNG per mesh on a collection this size (0.11-0.12 s and 0.2 MB each: ~35 s of a 600-mesh run);
  # the PLY files are written, the report draws one mesh's picture, and `owks describe MESH -w W
  # --alpha-from W/optimize/train/global.json --set keypoints.pictures=true` draws any mesh's at the run's alpha.
  pictures: false
