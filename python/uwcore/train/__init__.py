"""Training of uw's networks on simulator renders (``python -m uwcore.train <command>``).

This package holds what every training command shares; the commands themselves (``stereo``,
``segment``, ``restore``) are modules of this package that define ``COMMAND`` (a
:class:`~uwcore.train.cli.Command`) and are found by ``python -m uwcore.train``. Only
implemented commands exist: a missing one is absent from ``--help``.

Shared parts (torch is imported only where a function needs it):

- :mod:`.config`: run configs as dataclasses: command-line flags from the fields, printed at
  start, saved as ``config.json`` beside the checkpoints, loaded back on resume.
- :mod:`.seeds`: fixed, recorded seeds (Python, numpy, torch) and the data seeds of the splits
  (training 1 000 000+, validation 2 000 000+, evaluation 10 000+; see ``uwcore.split_range``).
- :mod:`.checkpoint`: atomic, resumable checkpoints (model, optimiser, step, RNG states, log).
- :mod:`.progress`: a plain-stderr progress bar with rate, ETA and metrics.
- :mod:`.log`: the loss/metric log (``log.csv`` and ``log.jsonl``) and a PNG of its curves.
- :mod:`.export`: ONNX export (the exporter ``uw-gpu`` and ONNX Runtime load) and a parity check
  against PyTorch with ONNX Runtime.
- :mod:`.model_card`: the model card written beside shipped weights (data seeds, command,
  epochs, wall time, metrics, date).
"""

from uwcore.train.checkpoint import Checkpointer
from uwcore.train.cli import Command
from uwcore.train.config import config_from_args, load_config, print_config, save_config
from uwcore.train.log import MetricsLog, plot_curves
from uwcore.train.model_card import ModelCard, write_model_card
from uwcore.train.progress import Progress
from uwcore.train.seeds import DataSeeds, seed_everything

__all__ = [
    "Checkpointer",
    "Command",
    "DataSeeds",
    "MetricsLog",
    "ModelCard",
    "Progress",
    "config_from_args",
    "load_config",
    "plot_curves",
    "print_config",
    "save_config",
    "seed_everything",
    "write_model_card",
]
