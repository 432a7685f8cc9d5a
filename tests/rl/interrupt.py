"""Interrupting a trainer as Ctrl-C would, after a number of actor steps (for the resume tests)."""

import pytest


def train_until_interrupted(trainer, after_steps):
    """Train until a KeyboardInterrupt arrives at actor step ``after_steps + 1``."""
    calls, original = {"n": 0}, trainer.actor.step

    def interrupted_step():
        calls["n"] += 1
        if calls["n"] > after_steps:
            raise KeyboardInterrupt
        return original()

    trainer.actor.step = interrupted_step
    with pytest.raises(KeyboardInterrupt):
        trainer.train(progress=False)
