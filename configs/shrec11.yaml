# SHREC'11 non-rigid (600 watertight meshes, 30 classes x 20, ~9.5k vertices) from the shared research data,
# assembled by ../shared/tools/get_shrec11.sh (see README) into $OWKS_DATA/SHREC11 (`make shrec11` sets OWKS_DATA to
# ../data), or give --set dataset=PATH; never copied into this repository. The labels are the folder's test.cla
# (its only .cla file); the work folder is runs/shrec11 under the current folder.
dataset: ${OWKS_DATA}/SHREC11
published: shrec11
workdir: runs/shrec11
jobs: 2
keypoints:
  # No keypoint PNG per mesh on a collection this size (0.11-0.12 s and 0.2 MB each: ~35 s of a 600-mesh run);
  # the PLY files are written, the report draws one mesh's picture, and `owks describe MESH -w W
  # --alpha-from W/optimize/train/global.json --set keypoints.pictures=true` draws any mesh's at the run's alpha.
  pictures: false
