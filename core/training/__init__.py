"""What every trainer shares: the optimisation loop with its budget and learning-rate schedule
(:mod:`.loop`)."""

from cell.core.training.loop import Budget, LoopState, Schedule, TrainLoop

__all__ = ["Budget", "LoopState", "Schedule", "TrainLoop"]
