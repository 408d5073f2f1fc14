"""
The offline chain's gyroscope errors: exact chunk → corrupted increments → the recursion.

``GyroErrorChain`` is what core.experiment.run_experiment drives when a run has sensor errors
(its ErrorChain protocol): the IMU error model of qref_ros.imu.sensor_errors applied to each
chunk of exact increments, with restart points for the pruned second pass.
"""
from __future__ import annotations

from typing import Any, List, Optional, Tuple

import numpy as np
from numpy.typing import NDArray
from qref_ros.core import _kernels
from qref_ros.core.algorithms import CoefficientAlgorithm
from qref_ros.core.experiment import KernelModel
from qref_ros.core.ideal_imu import delta_velocity, gravity_rule, GravityRule
from qref_ros.core.kinematics import check_lever_arm, LeverArm, NO_LEVER_ARM
from qref_ros.core.models import ReferenceModel
from qref_ros.imu.sensor_errors import COMPILED_DRAW_TACTS, ImuErrorConfig, SensorErrorModel

FloatArray = NDArray[np.float64]

SEGMENTS_LIMIT = 4096
"""Most restart points a run with IMU errors keeps for its pruned second pass."""


class GyroErrorChain:
    """
    The chain's gyroscope errors: exact chunk → corrupted increments → the recursion.

    A run too long to store its error series needs the fitted line before it can measure the
    harmonic amplitude. Regenerating the whole run would draw every error again (most of the
    cost), so the first pass keeps, per segment of chunks, a restart point (the algorithm's and
    the gyroscope's state, a few hundred bytes) and the box and extreme rows of its φ. With the
    line known, a segment whose box cannot hold a residual as large as an extreme row's is
    skipped; the others are run again from their restart points. The largest residual is then
    the one the full second pass finds, to the bit: it lies in a segment that is run again.
    """

    def __init__(self, config: ImuErrorConfig, lever_arm: LeverArm = NO_LEVER_ARM) -> None:
        self.model = SensorErrorModel.from_config(config)
        self.needs_force = any(v != 0.0 for v in config.gyroscope.g_sensitivity)
        self.lever_arm = check_lever_arm(lever_arm)
        """Where the IMU sits (body axes, m): the g-sensitivity's specific force is there."""
        self.dt = 0.0
        self.gravity = 0.0
        self.rule: Optional[GravityRule] = None
        self.state: Any = None
        self.every = 0
        self.chunk = 1
        self.restarts: List[Tuple[int, Tuple[Any, ...]]] = []
        self.boxes: List[List[Any]] = []

    def prepare(self, dt: float, gravity: float) -> None:
        """Set the tact and gravity; load the compiled error kernels before the run is timed."""
        self.dt = dt
        self.gravity = float(gravity)
        self.rule = None
        rows = np.zeros((COMPILED_DRAW_TACTS, 3))
        self.model.apply_gyro(self.model.start(), 1, dt, rows, rows)

    def restart(self, chunk: int, chunks: int = 0) -> None:
        """Start the error streams afresh; keep restart points when ``chunks`` > 0."""
        self.state = self.model.start()
        self.buffers = (np.empty((chunk, 3)), np.empty((chunk, 4)))
        self.chunk = chunk
        self.every = -(-chunks // SEGMENTS_LIMIT) if chunks else 0
        self.restarts, self.boxes = [], []

    def _segment_start(self, start: int) -> bool:
        return bool(self.every) and (start // self.chunk) % self.every == 0

    def keep(self, start: int, state: Any) -> None:
        """At a segment's first step: keep the algorithm's state (``advance`` the errors')."""
        if self._segment_start(start):
            self.restarts.append((start, (state.quaternion.copy(), state.history.copy(),
                                          state.pending, state.updates)))
            self.boxes.append([])

    def advance(self, alg: CoefficientAlgorithm, state: Any, model: ReferenceModel,
                source: Optional[KernelModel], start: int, n: int,
                out: FloatArray) -> Tuple[FloatArray, FloatArray]:
        """Run steps start+1 … start+n; return Λ_est and the exact Λ_ref at each update."""
        dt = self.dt
        increments, truth = self.buffers[0][:n], self.buffers[1][:n]
        if source is not None:
            _kernels.sample(source, start, n, dt, increments, truth)
        else:
            increments[:] = model.increments(dt, n, start=start)
            truth[:] = model.quaternion(np.arange(start + 1, start + n + 1) * dt)
        if self._segment_start(start):
            self.restarts[-1] = (start, (*self.restarts[-1][1], self._saved()))
        # The emulator's mean specific force Δv_n/Δt (the same computation, so the same
        # bytes), needed only by a g-sensitivity.
        force = None
        if self.needs_force:
            self.rule = self.rule or gravity_rule(model.harmonics, dt)
            force = delta_velocity(model, start + 1, n, dt, self.gravity, self.lever_arm,
                                   self.rule) / dt
        corrupted = self.model.apply_gyro(self.state, start + 1, dt, increments, force)
        window = alg.samples_per_update
        q_est = alg.advance(state, corrupted.increment, out=out[:n // window])
        return q_est, np.ascontiguousarray(truth[window - 1::window])

    def bound(self, first: int, step_time: float, phi: FloatArray) -> None:
        """Add a chunk's φ to its segment's box: (τ range, min, max, extreme rows, their τ)."""
        if not self.every:
            return
        columns = np.ascontiguousarray(phi.T)  # reductions along contiguous rows are fast
        rows = np.concatenate([np.argmin(columns, axis=1), np.argmax(columns, axis=1)])
        times = (first + 1 + rows) * step_time
        self.boxes[-1].append(((first + 1) * step_time, (first + len(phi)) * step_time,
                               columns.min(axis=1), columns.max(axis=1), phi[rows].copy(),
                               times))

    def residual_peak(self, alg: CoefficientAlgorithm, model: ReferenceModel,
                      source: Optional[KernelModel], used: int, frame: int,
                      step_time: float, t_center: float, line: FloatArray) -> float:
        """Largest ‖φ − line‖² of the run: the boxes prune, the kept segments run again."""
        slope, offset = line[0], line[1]
        upper, lower = [], 0.0
        for boxes in self.boxes:
            t0 = np.array([b[0] for b in boxes]) - t_center
            t1 = np.array([b[1] for b in boxes]) - t_center
            lo = np.array([b[2] for b in boxes])
            hi = np.array([b[3] for b in boxes])
            ends = np.stack([offset + slope * t0[:, None], offset + slope * t1[:, None]])
            reach = np.maximum(hi - ends.min(axis=0), ends.max(axis=0) - lo)
            upper.append(float(np.max(np.sum(reach * reach, axis=1))))
            for box in boxes:
                r = box[4] - offset - np.outer(box[5] - t_center, slope)
                lower = max(lower, float(np.max(np.sum(r * r, axis=1))))
        window, chunk = alg.samples_per_update, self.chunk
        peak = 0.0
        every, self.every = self.every, 0
        for (begin, saved), bound in zip(self.restarts, upper):
            if bound * (1.0 + 1e-9) < lower:  # rounding margin: never skip the largest
                continue
            state = alg.start(saved[0])
            state.history[:] = saved[1]
            state.pending, state.updates = saved[2], saved[3]
            self._restore(saved[4])
            end = min(used, begin + every * chunk)
            for start in range(begin, end, chunk):
                n = min(chunk, end - start)
                q_est, q_ref = self.advance(alg, state, model, source, start, n,
                                            np.empty((n // window, 4)))
                peak = max(peak, _kernels.residual_peak(q_est, q_ref, frame, start // window,
                                                        step_time, t_center, line))
        return peak

    def _saved(self) -> Tuple[Any, ...]:
        gyro = self.state.gyroscope
        return (gyro.last_index, gyro.turn_on_bias.copy(), gyro.walk_bias.copy(),
                gyro.markov_bias.copy(), gyro.remainder.copy(),
                *(g.bit_generator.state for g in (gyro.white, gyro.walk, gyro.markov)))

    def _restore(self, saved: Tuple[Any, ...]) -> None:
        self.state = self.model.start()
        gyro = self.state.gyroscope
        gyro.last_index = saved[0]
        gyro.turn_on_bias[:], gyro.walk_bias[:] = saved[1], saved[2]
        gyro.markov_bias[:], gyro.remainder[:] = saved[3], saved[4]
        for generator, bits in zip((gyro.white, gyro.walk, gyro.markov), saved[5:]):
            generator.bit_generator.state = bits
