# @package _global_
# The optimisation that `data=esd` brings (train.yaml picks recipe/<data>.yaml when one
# exists): the paper's settings, as experiment=paper.
defaults:
  - /experiment/paper
