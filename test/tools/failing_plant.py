"""A plant that raises in its first step where its mass is above 2 kg: a bug in a user's plant,
for the campaign's test of a task that fails on its worker (test/test_campaign.py)."""

import numpy as np

from aerial_ftc.core.model import QuadrotorPlant


class FailingPlant(QuadrotorPlant):
    def step(self, x, held):
        if np.any(np.asarray(self.params.mass) > 2.0):
            raise RuntimeError("this plant fails above 2 kg")
        return super().step(x, held)
