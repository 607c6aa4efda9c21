# Primary config of `python train.py` (see docs/training.md).
#   python train.py                                   # GMNN on the synthetic default, object vs background (10-15 min on 2 CPU cores)
#   python train.py data=synthetic                    # the same data with the 16 ESD classes
#   python train.py model=pointmixer trainer=cpu      # another variant
#   python train.py model=gmnn data=esd data.root=/path/to/ESD experiment=paper
#   python train.py -m model=gmnn,pointmixer,gtnn     # multirun, one folder per variant
# _self_ comes before recipe and experiment so that they (`# @package _global_`) can
# override the keys set in this file (optimizer, scheduler, ...). recipe/<data>.yaml, when
# there is one, is the optimisation that data brings: data=esd -> the paper's settings.
defaults:
  - gmnn_train                 # the keys, types and defaults: gmnn.config.sections.TrainConfig
  - data: synthetic_agnostic   # the synthetic default, object vs background (conf/data/)
  - model: gmnn
  - trainer: default
  - logger: csv
  - callbacks: default        # checkpointing (best, last); callbacks=early_stopping adds early stopping
  - _self_
  - optional recipe: ${oc.select:data,none}
  - experiment: null
  - override hydra/job_logging: gmnn   # Hydra's default, the log file opened at its first record

# The top-level keys (plugins, seed, deterministic, ckpt_path, init_from, evaluate,
# output_dir, overwrite_run) and the optimizer, scheduler, metrics and report sections have
# their keys, types and defaults in gmnn/config/ (docs/training.md, "Configuration"): the
# default optimisation is AdamW (lr 3e-3, wd 0.01) + warm-up/cosine, chosen so the synthetic
# default run converges within minutes on a CPU; the paper's is `experiment=paper`. The
# losses are nodes of the segmentor (docs/overview.md), set here for every model:
# python train.py model.loss.name=focal +model.loss.gamma=2
model:
  loss:
    name: cross_entropy   # or focal (+ gamma)
    # null, a list of num_classes numbers, or inverse_frequency (1/sqrt(freq) over the training
    # split): the default weighs the rare object classes up, so short runs do not settle on
    # "all background" (the paper does not say; experiment=paper sets null)
    class_weights: inverse_frequency
    label_smoothing: null  # cross_entropy's option (null: its default, 0; focal takes gamma instead)
  # the instance head's loss (model.instance_head; gmnn/training/instance_losses.py), added to
  # the semantic loss times weight; name null: the head's own (offsets: offset_l1, embedding:
  # discriminative). Ignored by a model without an instance head.
  instance_loss:
    weight: 1.0
    name: null
# an object-level term for the classes (gmnn/training/object_losses.py, issue 28): each
# ground-truth object's events pooled (mean logits) and classified, cross-entropy per object,
# times weight, added to the loss; weight 0: off
object_loss:
  weight: 0.0
  name: mean_logits
# the object head of the point models (model.object_head, gmnn/models/object_heads.py, issue 28):
# each instance group classified as a whole by a PointNet over its normalised positions, its
# class given to its events. null: none (the object-vs-background default); data=synthetic's
# recipe sets {name: pointnet}; ++point_object_head.width=128 changes a key. Frame models
# (evsegnet, ess) have none and ignore it. conf/model/gmnn.yaml reads it as model.object_head.
point_object_head: null
hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}-${run_id:}   # run_id: random per process (same-second runs)
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}-${run_id:}
    subdir: ${hydra.job.num}_${hydra.runtime.choices.model}
  # .hydra/ is written by the run itself once its checks pass and it holds its folder
  # (gmnn.training.train.save_hydra_files): a refused run must not replace another's
  output_subdir: null
  job:
    chdir: false
