"""gmnn: Graph Mixer Neural Networks for per-event segmentation of event-camera streams."""

import os as _os
import sys as _sys

__version__ = "0.1.0"

# torch's OpenMP threads (libgomp) spin for a while after every parallel region; gmnn's
# compiled kernels (kNN, edge mixing, gather-sum backward) run in their own threads on the
# same cores right after torch ops and lose the cores to that spin. A shorter spin measured
# GMNN's training step 11-18 % cheaper on 2 cores (docs/benchmarks.md). libgomp
# reads it once, when torch loads: so only when torch is not imported yet and neither
# GOMP_SPINCOUNT nor OMP_WAIT_POLICY is set (the user's choice wins).
SPINCOUNT_DEFAULT = "10000"
if "torch" not in _sys.modules and not {"GOMP_SPINCOUNT", "OMP_WAIT_POLICY"} & set(_os.environ):
    _os.environ["GOMP_SPINCOUNT"] = SPINCOUNT_DEFAULT
