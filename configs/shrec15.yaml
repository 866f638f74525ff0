# SHREC'15 non-rigid (1200 meshes, 50 classes of 24) laid out as distributed:
#   <dataset>/T0.off ... T1199.off and the toolkit's test.cla (the labels: the folder's only .cla file), the dataset
#   being $OWKS_DATA/SHREC15NonRigidTestDB (`make shrec15` sets OWKS_DATA to ../data). Or give the paths:
#   owks run shrec15 --set dataset=/data/SHREC15NonRigidTestDB [--set labels.cla=/data/test.cla]
# The work folder is runs/shrec15 under the current folder.
dataset: ${OWKS_DATA}/SHREC15NonRigidTestDB
published: shrec15
workdir: runs/shrec15
jobs: 2
keypoints:
  # No keypoint PNG per mesh on a collection this size (0.11-0.12 s and 0.2 MB each on SHREC'11 meshes, so ~70 s of
  # a 1200-mesh run on 2 workers); the PLY files are written, the report draws one mesh's picture, and
  # `owks describe MESH -w W --alpha-from W/optimize/train/global.json --set keypoints.pictures=true` draws any
  # mesh's at the run's alpha.
  pictures: false
