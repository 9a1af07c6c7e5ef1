"""The frames of one episode as they are sampled: state, action and wrist image at a fixed rate.

Frame ``k`` is the cell at ``k / fps`` s of simulated time after the episode started. Its
``action`` is the command in force at the *next* frame's instant, ``(k + 1) / fps``: what a
policy running at ``fps`` outputs after seeing frame ``k`` to reproduce the motion. The last
frame's action is the command in force at its own instant (the arm holds it).
"""

from __future__ import annotations

import numpy as np

from cell.core.errors import ValidationError


class EpisodeFrames:
    """The growing frame buffer of one episode, for ``joint_names`` (the gripper opening follows
    them in state and action) and wrist images of ``height`` × ``width`` px, at ``fps``."""

    def __init__(self, joint_names: tuple[str, ...], *, fps: int, height: int, width: int) -> None:
        if fps < 1:
            raise ValidationError(f"fps must be ≥ 1, got {fps}", field="fps")
        self.joint_names = tuple(joint_names)
        self.fps = int(fps)
        self.height, self.width = int(height), int(width)
        self._states: list[np.ndarray] = []
        self._actions: list[np.ndarray] = []
        self._images: list[np.ndarray] = []

    @property
    def dim(self) -> int:
        """Entries of a state or action vector: the joints, then the gripper."""
        return len(self.joint_names) + 1

    def __len__(self) -> int:
        return len(self._states)

    def add(self, q: np.ndarray, width: float, q_cmd: np.ndarray, width_cmd: float, image: np.ndarray) -> None:
        """Append the next frame: measured joints ``q`` (rad) and gripper opening ``width`` (m),
        the commands in force now, ``q_cmd`` (rad) and ``width_cmd`` (m), and the wrist ``image``
        (H×W×3 uint8 RGB). The commands also become the previous frame's action."""
        state = np.append(np.asarray(q, np.float64).reshape(-1), float(width)).astype(np.float32)
        command = np.append(np.asarray(q_cmd, np.float64).reshape(-1), float(width_cmd)).astype(np.float32)
        for name, v in (("state", state), ("command", command)):
            if v.shape != (self.dim,) or not np.all(np.isfinite(v)):
                raise ValidationError(f"{name} must be {self.dim} finite numbers, got {v}", field=name)
        img = np.asarray(image)
        if img.shape != (self.height, self.width, 3) or img.dtype != np.uint8:
            raise ValidationError(f"the wrist image must be {self.height}×{self.width}×3 uint8, got {img.shape} "
                                  f"{img.dtype}", field="image")
        if self._actions:
            self._actions[-1] = command
        self._states.append(state)
        self._actions.append(command)
        self._images.append(np.ascontiguousarray(img))

    def repeat_last(self) -> None:
        """Append a copy of the last frame (a frame instant the sampler saw no cycle at: the cell
        held still, or time jumped)."""
        if not self._states:
            raise ValidationError("no frame to repeat", field="frames")
        self._states.append(self._states[-1].copy())
        self._actions.append(self._actions[-1].copy())
        self._images.append(self._images[-1])

    def states(self) -> np.ndarray:
        """(N, dim) float32: joints (rad), gripper opening (m)."""
        return np.stack(self._states) if self._states else np.zeros((0, self.dim), np.float32)

    def actions(self) -> np.ndarray:
        """(N, dim) float32: joint commands (rad), gripper opening command (m)."""
        return np.stack(self._actions) if self._actions else np.zeros((0, self.dim), np.float32)

    def images(self) -> np.ndarray:
        """(N, H, W, 3) uint8 RGB."""
        return np.stack(self._images) if self._images else np.zeros((0, self.height, self.width, 3), np.uint8)

    def timestamps(self) -> np.ndarray:
        """(N,) float32 s: ``k / fps``."""
        return (np.arange(len(self), dtype=np.float64) / self.fps).astype(np.float32)
