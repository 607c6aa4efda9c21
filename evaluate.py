"""Evaluate checkpoints and write the report: ``python evaluate.py ckpt=... [data=...]``
(config: conf/eval.yaml, docs/evaluation.md). The same command as ``python -m gmnn evaluate``:
:mod:`gmnn.commands.evaluate`."""

from gmnn.commands.evaluate import main

if __name__ == "__main__":
    main()
