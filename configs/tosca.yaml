# TOSCA (81 meshes, 9 classes) from the shared research data; never copied into this repository.
# The meshes are looked up in $OWKS_DATA/tosca_5k (`make tosca` sets OWKS_DATA to ../shared/data), or give
# --set dataset=PATH; the work folder is runs/tosca under the current folder.
dataset: ${OWKS_DATA}/tosca_5k
workdir: runs/tosca
jobs: 2
