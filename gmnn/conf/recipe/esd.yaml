# @package _global_
# The optimisation that `data=esd` brings (train.yaml picks recipe/<data>.yaml when one
# exists): the paper's recipe, experiment=paper (only what the paper states).
defaults:
  - /experiment/paper
