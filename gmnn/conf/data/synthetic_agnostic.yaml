# The data of a plain `python train.py`: the synthetic default (conf/data/synthetic.yaml)
# with the class-agnostic task, object (1) vs background (0). Telling the 10 known object
# classes apart does not converge within the default run's ten CPU minutes (docs/results.md:
# about twice the all-background reference), object vs background does; `data=synthetic`
# is the same data with the 16 ESD classes.
defaults:
  - synthetic
  - _self_

class_agnostic: true
num_classes: 2
