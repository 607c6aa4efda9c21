# What the evaluation report measures (used after training and by evaluate.py).
# val = the validation split (it picks the checkpoint; reported apart), known = test_known (held-out
# known-object sequences, never used for selection), unknown = test (unknown objects)
splits: [val, known, unknown]
max_batches: null          # evaluate only the first N batches of each split (quick looks)
boundary_px: 2.0           # an FP is "on a boundary" within this distance (px) of a GT object's contour
boundary_close_px: 3.0     # the object's filled mask: closing of its events' pixels with this disc, then hole filling
device: auto               # auto = cuda when available
paper_reference: true      # show the paper's published numbers beside ours (labelled)
chance_reference: true     # also score "all background" on the same splits (gmnn.evaluation.reference)
matching:                  # none: class ids as they are; hungarian: per window, predicted object labels
  val: none
  known: none              #   matched one-to-one to the ground-truth objects first (unknown objects were
  unknown: hungarian       #   never seen in training, so their class ids cannot be predicted)
timing:
  enabled: true
  num_graphs: 40           # the paper times 40 graphs
  batch_size: 40
  repeats: 1
  warmup: 1
plots:
  enabled: true
  num_windows: 3           # windows drawn truth vs prediction (those with the most objects)
progress: true             # a bar per split with events per second (only on a terminal)
