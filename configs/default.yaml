# owks: every parameter with its default (the paper's values where the paper gives one).
# Relative paths in a config are taken relative to its file's folder; in the configs shipped with owks (this
# folder: `owks run NAME`), relative to the current folder. A path may start with ${NAME}: environment variable NAME.
dataset: null            # folder of meshes (OFF/OBJ/PLY/STL, searched recursively)
published: null          # published figures printed beside ours: shrec11 (Pickup et al. 2015) or shrec15; the
                         # paper's own SHREC'15 figures are always shown
workdir: runs/default    # artefacts: meshes/<id>/*.h5, optimize/, retrieval/, evaluation/
jobs: 2                  # parallel workers; each gets one BLAS thread
backend: loky            # loky (this machine), dask (a dask.distributed cluster), sequential
scheduler: null          # dask scheduler address, e.g. tcp://10.0.0.1:8786 (backend: dask)
labels:
  cla: null              # PSB .cla file; default: a single *.cla in the dataset folder, else folder names,
                         # else the leading letters of the file names (cat10 -> cat)
mesh:
  max_vertices: 500000   # larger meshes are refused before parsing (k = 300 eigenvectors alone need
                         # 2.4 GB per million vertices); raise it deliberately for bigger meshes
  min_component_area: 0.0  # drop connected components below this fraction of the area (0: keep all; docs/method.md §1)
  split_pinches: false   # one vertex per fan where faces meet in a single point (scans: parts that touch; §1)
laplacian:
  operator: cotangent    # cotangent (libigl) or robust: intrinsic Delaunay, PSD on poor meshes (docs/method.md §2)
  mass: voronoi          # the cotangent operator's lumped mass: voronoi (docs/method.md §2) or barycentric
eigen:
  k: 300                 # eigenpairs (clamped to n - 1 on tiny meshes)
  solver: auto           # auto: certified block Lanczos (fast), falling back to reference (scipy eigsh
                         # shift-invert, docs/method.md §3) when it cannot certify; or fast, or reference
  tol: 1.0e-8            # max relative residual and |Phi^T M Phi - I|; a mesh above it fails
  seed: 0                # start vector of the solver
wks:
  n_energies: 100        # M energies, e_j = linspace(log E_1, log E_K / 1.02, M)
  alpha: 7.0             # sigma = alpha * delta, delta = (e_max - e_min) / M; 7 is the paper's standard WKS
histogram:
  bins: 10               # b, bins of each histogram
  quantile: 0.99         # shared bin range [0, this quantile of all values of the shapes compared]
  weighted: true         # counts weighted by vertex area (false: the paper's literal unweighted counts)
baselines:
  hks_times: 100         # HKS times log-spaced in [4 ln 10 / E_K, 4 ln 10 / E_1]
  sihks_frequencies: 6   # SI-HKS: first |FFT| frequencies kept
  gps_components: 20     # GPS embedding dimensions
  gps_pairs: 20000       # vertex pairs sampled (by area) for the GPS distance histogram
  gps_bins: 32
  seed: 0
keypoints:               # W/keypoints/<id>.ply (always) and .png, written by every describe
  pictures: true         # the PNG (~0.25 s a mesh at 9.5k vertices); false on big collections
mpso:                    # the paper's Table 1
  swarm_size: 10
  iterations: 50
  w_max: 0.9             # inertia decreases linearly from w_max to w_min
  w_min: 0.4
  c1: 2.0
  c2: 2.0
  bounds: [1.0, 30.0]    # search range of alpha
  velocity_clamp: 0.2    # fraction of the range
  runs: 10               # repeated runs with seeds seed .. seed + runs - 1; alpha_opt is their mean
  seed: 0
split:                   # per-class train/test split: optimizers see only train, metrics use test
  train_fraction: 0.5
  seed: 0
retrieval:
  metric: l1             # histogram descriptors: l1 (the paper), l2, chi2 or emd (l1 of cumulative histograms,
                         # the 1-D Wasserstein distance per histogram)
  metrics: []            # per-descriptor choices, e.g. [wks-multiscale=emd, bof-hks=l1]
  top: 6                 # ranked list length printed for a query
spectrum:                # shapedna: the first eigenvalues of the unit-area shape (docs/method.md §13)
  n: 50                  # eigenvalues compared (at most k - 1) when selection.spectrum is false
  form: scaled           # raw, log, scaled (lambda_i / i) or weyl (log lambda_i / i less its median: better on cut
                         # shapes, not on every collection; docs/method.md §13)
  metric: l1             # l1 or l2, when selection.spectrum is false
bof:                     # bof-wks, bof-hks: bags of features, vocabularies learnt on the training split
  words: 64              # vocabulary size (k-means, k-means++ start)
  columns: 8             # signature scales used as features (evenly spaced of the M energies / T times)
  samples: 1000          # vertices per training shape given to the k-means
  seed: 0
  metric: chi2
fusion:                  # owks-fused: MPSO-tuned weights of a sum of normalised distance matrices
  components: [shapedna, bof-wks, bof-hks, wks-multiscale, hks-multiscale, sihks, gps, owks-global, area]
  objective: ft+dcg      # tuned for 1 - this score of the training queries: ft, dcg or ft+dcg (their mean)
  weight_max: 1.0        # each weight searched in [0, weight_max] (the swarm settings are mpso's)
selection:               # choices made on held-out folds of the training split only (docs/method.md §16)
  folds: 5               # stratified folds of the training shapes (a class of at most this many: one shape a fold)
  seed: 0                # seeds the folds
  spectrum: true         # shapedna's length (10 ... k - 1) and metric (l1, l2) chosen by the folds
  learned: true          # lda, a shrunk linear discriminant of the fusion's components, and its share in owks-fused
  metrics: true          # the metric (l1, l2, chi2, emd) of wks-multiscale, hks-multiscale, bof-wks and bof-hks
robustness:
  augment: []            # FAMILY:STRENGTH copies of the training shapes lda and owks-fused learn from, e.g. [partial:2]
