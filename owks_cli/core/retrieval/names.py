"""The names of the retrieval descriptors owks computes (docs/method.md §9, §13), for the config's checks.

Kept apart from the code that computes them so that the config (and every command's start) can check a name
without importing the numerics; a test checks that a run computes exactly these.
"""

#: Every descriptor a run can compute, ``owks-fused`` (the fusion of others) included.
DESCRIPTORS = ("owks", "owks-paper", "owks-global", "owks-global-discriminative", "owks-multi-alpha", "wks",
               "wks-multiscale", "hks", "hks-multiscale", "sihks", "gps", "shapedna", "area", "bof-wks", "bof-hks",
               "lda", "owks-fused")
