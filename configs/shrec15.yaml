# SHREC'15 non-rigid (1200 meshes, 50 classes of 24) laid out as distributed:
#   <dataset>/T0.off ... T1199.off and the toolkit's test.cla. Set the path to your copy:
#   owks run configs/shrec15.yaml --set dataset=/data/SHREC15NonRigidTestDB --set labels.cla=/data/test.cla
dataset: ../data/SHREC15NonRigidTestDB
published: shrec15
workdir: ../runs/shrec15
jobs: 2
labels:
  cla: ../data/SHREC15NonRigidTestDB/test.cla
keypoints:
  # No keypoint PNG per mesh on a collection this size (0.11-0.12 s and 0.2 MB each on SHREC'11 meshes, so ~70 s of
  # a 1200-mesh run on 2 workers); the PLY files are written, the report draws one mesh's picture, and
  # `owks describe MESH -w W --alpha-from W/optimize/train/global.json --set keypoints.pictures=true` draws any
  # mesh's at the run's alpha.
  pictures: false
