# The default job: the project's own generated dataset (make demo generates it first).
dataset: ../demo-data
workdir: ../runs/demo
jobs: 2
