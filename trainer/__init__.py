"""varimo.trainer: take loading (on the readers of varimo.formats), features, SLFM fitting and
model baking (NumPy + SciPy). ``Trainer(TrainOptions(...)).fit(load_takes(...)).save(path)``
is the one entry point; ``varimo train`` calls it."""

from .options import TrainOptions
from .slfm import SLFM
from .takes import load_takes
from .trainer import Trainer

__all__ = ["SLFM", "TrainOptions", "Trainer", "load_takes"]
