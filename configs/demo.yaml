# The default job: the project's own generated dataset (make demo generates it first: 8 classes x 6 poses at
# resolution 48, ~2100 vertices a mesh). Five MPSO runs instead of ten keep `make demo` within CI's 3 minutes.
# Paths are relative to the current folder: `owks demo-data demo-data` there first, then `owks run demo`.
dataset: demo-data
workdir: runs/demo
jobs: 2
mpso:
  runs: 5
