"""A camera's pixel noise drawn one frame ahead, on another core, with the very draws of its stream.

A front-camera frame's noise is 307,200 normal draws from the robot's render stream, about 4 ms of a
frame's 5. The draws are the same whenever they are made, as long as nothing else draws from the
stream in between; so the next frame's block is drawn in a worker thread while the robot goes on
(numpy fills the block without the GIL), and the frame takes it when it is rendered. Each value is
what `Generator.normal(loc, scale, shape)` gives at that point of the stream — loc + scale·z with z
its standard normal — so a trial is the same with or without the prefetch
(tests/robot/test_noise.py draws both ways and compares them bit for bit).
"""

from __future__ import annotations

import threading
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

_executor: ThreadPoolExecutor | None = None
_executor_lock = threading.Lock()


def _worker() -> ThreadPoolExecutor:
    # one thread for every camera of the process: a fill is 3–4 ms, and a robot waits for its own only
    global _executor
    with _executor_lock:
        if _executor is None:
            _executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="camera-noise")
        return _executor


def normal_float32(rng, loc: float, scale: float, shape) -> np.ndarray:
    """`rng.normal(loc, scale, shape)` as float32, from a Generator or a PrefetchedNormals (whose
    worker casts it ahead)."""
    if isinstance(rng, PrefetchedNormals):
        return rng.normal_float32(loc, scale, shape)
    return rng.normal(loc, scale, shape).astype(np.float32)


class PrefetchedNormals:
    """Stands for a Generator that only ever draws `normal(loc, scale, shape)` of one shape.

    The stream must be this object's alone from the first draw on: a draw made on the Generator
    itself between two frames would come after the prefetched block in the stream but before it in
    the trial, so it is detected (the stream's state is compared when the block is ordered, before
    it is drawn and when it is taken) and refused."""

    def __init__(self, rng: np.random.Generator, shape: tuple[int, ...]):
        self.rng, self.shape = rng, tuple(shape)
        self._next: Future | None = None
        self._state_after: dict | None = None  # the stream's state once the pending block is drawn
        self._foreign = False  # the stream moved between the block's order and its draw
        self._scaled: tuple | None = None  # (loc, scale, the pending block as float32 for them)

    def normal(self, loc: float, scale: float, size) -> np.ndarray:
        return loc + scale * self._take(loc, scale, size)[0]

    def normal_float32(self, loc: float, scale: float, size) -> np.ndarray:
        """`normal(loc, scale, size).astype(np.float32)`, cast in the worker too when the frame asks
        for the loc and scale of the frame before (a camera's noise does not change)."""
        z, scaled = self._take(loc, scale, size)
        return scaled if scaled is not None else (loc + scale * z).astype(np.float32)

    def _take(self, loc: float, scale: float, size) -> tuple[np.ndarray, np.ndarray | None]:
        if tuple(np.atleast_1d(size)) != self.shape:
            raise ValueError(f"this stream draws blocks of {self.shape}, not {size}")
        scaled = None
        if self._next is None:
            z = self.rng.standard_normal(self.shape)
        else:
            z = self._next.result()
            if self._foreign or self.rng.bit_generator.state != self._state_after:
                raise RuntimeError("the render stream was drawn from beside its prefetched camera noise")
            if self._scaled is not None and self._scaled[:2] == (loc, scale):
                scaled = self._scaled[2]
        # the next block, cast in the worker for this loc and scale (a camera's noise does not change)
        self._next = _worker().submit(self._fill, self.rng.bit_generator.state, (loc, scale))
        return z, scaled

    def _fill(self, ordered_at: dict, last: tuple[float, float]) -> np.ndarray:
        self._foreign = self.rng.bit_generator.state != ordered_at
        z = self.rng.standard_normal(self.shape)
        self._state_after = self.rng.bit_generator.state
        loc, scale = last
        self._scaled = (loc, scale, (loc + scale * z).astype(np.float32))
        return z
