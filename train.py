"""Train a model: ``python train.py [overrides]`` (config: conf/train.yaml, docs/training.md).

The same command as ``python -m gmnn train``: :mod:`gmnn.commands.train`.
"""

from gmnn.commands.train import main

if __name__ == "__main__":
    main()
