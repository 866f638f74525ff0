# TOSCA (81 meshes, 9 classes) from the shared research data; never copied into this repository.
dataset: ../../shared/data/tosca_5k
workdir: ../runs/tosca
jobs: 2
