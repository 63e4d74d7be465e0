"""A recorded simulation: robot and boxes at every physics substep, which is what the renderer draws.

Kept apart from the simulator so that rendering needs only this record (it
can be rebuilt from saved arrays, or made by hand in a test).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """Samples of one execution, with the plan's own geometry for comparison.

    ``step[k]`` is the index of the plan step running at sample ``k``
    (``len(step_labels)`` during the final settling); ``status[k, b]`` is
    0 waiting, 1 held, 2 placed (see :mod:`gtpmip.robots.warehouse.world`).
    """

    title: str
    box_names: tuple[str, ...]
    box_side: float
    robot_radius: float
    time: np.ndarray        # (N,) seconds
    step: np.ndarray        # (N,) int
    robot: np.ndarray       # (N, 2)
    boxes: np.ndarray       # (N, B, 3): x, y, angle
    status: np.ndarray      # (N, B) int8
    step_labels: tuple[str, ...]
    waypoints: np.ndarray   # (S + 1, 2): the planned robot position initially and after each step
    targets: tuple[tuple[str, np.ndarray], ...]  # (box, g) of every planned place

    def __len__(self) -> int:
        return len(self.time)

    def frame_indices(self, max_frames: int) -> np.ndarray:
        """Samples to draw: all if at most ``max_frames``, else ``max_frames`` evenly spread, last included."""
        if max_frames < 1:
            raise ValueError(f"max_frames must be at least 1, got {max_frames}")
        n = min(len(self), max_frames)
        if n == 1:
            return np.array([len(self) - 1])
        return np.linspace(0, len(self) - 1, n).round().astype(int)

    def caption(self, k: int) -> str:
        """What is happening at sample ``k``: the time and the plan step."""
        s = int(self.step[k])
        what = (f"step {s + 1}/{len(self.step_labels)}: {self.step_labels[s]}"
                if s < len(self.step_labels) else "settling")
        return f"t = {self.time[k]:5.2f} s   {what}"
