# SHREC'15 non-rigid (1200 meshes, 50 classes of 24) laid out as distributed:
#   <dataset>/T0.off ... T1199.off and the toolkit's test.cla. Set the path to your copy:
#   owks run configs/shrec15.yaml --set dataset=/data/SHREC15NonRigidTestDB --set labels.cla=/data/test.cla
dataset: ../data/SHREC15NonRigidTestDB
published: shrec15
workdir: ../runs/shrec15
jobs: 2
labels:
  cla: ../data/SHREC15NonRigidTestDB/test.cla
