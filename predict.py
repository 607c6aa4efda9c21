"""Predict per-event labels with a trained model:
``python predict.py ckpt=PATH input=REC [output=PATH] [format=h5|csv|npz] [device=cpu|cuda|auto] ...``
(config: conf/predict.yaml, docs/predict.md). The same command as ``python -m gmnn predict``:
:mod:`gmnn.commands.predict`.
"""

from gmnn.commands.predict import main

if __name__ == "__main__":
    main()
