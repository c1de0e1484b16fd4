"""Live estimation of the faults: camera-sensor effectiveness ``omega``, actuator
effectiveness ``theta`` per input, and the rate gyros' biases, with their uncertainty.

An extended Kalman filter on the augmented state

    z = [x (4), omega, theta_1 .. theta_m, b_1 .. b_r]

(plant state, the camera sensor's effectiveness, each motor's, the bias of each rate
channel), with the faulted plant of :mod:`gcs.model.faults` and the known nonlinearities:

    x(t + 1) = Ad x(t) + Bd (theta * sat(u(t)) + g(sat(u(t))))
    y_cam(t) = omega x_3(t) + f(x_3(t)) + v,   y_rate(t) = x_rate(t) + b + v,
    y_angle(t) = x_angle(t) + v,

the parameters and biases as random walks (Simon, *Optimal State Estimation*, 2006, sec.
13.1: the EKF; sec. 10.2 on parameter estimation by state augmentation).

Robust to the link: it runs ``lag`` samples behind the newest tick (sans-IO, the caller
passes the tick's sample), so that every measurement with a delay within the bound has
come and every echo that can tell which command was applied at a sample has too (the
echoes carry the last few samples' ages, see :mod:`gcs.control.applied`); a lost
measurement is a prediction only; a command no echo told is predicted with its guess and
its spread added to the process noise. Sensor noise enters through the measurement
covariance, the gyro bias as states (left out, a bias of a few mrad/s reads as an
``omega`` wrong by 0.1-0.2).

Excitation: only a moving loop tells ``omega`` from the camera angle and ``theta`` from the
state; at rest the estimate stays where it is while its variance grows with the random
walk, so the uncertainty says when it no longer knows (:attr:`FaultEstimate.identified`).
A fault that changes shows as innovations too large for the filter's covariance: a
windowed chi-square test of the normalised innovations then widens the parameters'
covariance to the prior, so that the filter learns the new value at the speed of its
first samples rather than of the random walk.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import scipy.stats
from numpy.typing import NDArray

from gcs.control.applied import AppliedRecord
from gcs.control.correction import invert
from gcs.control.faultstate import FaultEstimate
from gcs.model.faults import Nonlinearity
from gcs.model.plant import CAMERA_STATE_INDEX
from gcs.model.sensors import RATE_STATES

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]


@dataclass(frozen=True)
class FaultEstimatorConfig:
    """How the fault estimator is set up (see :func:`gcs.control.active.estimator_config`
    for the values taken from a scenario)."""

    ad: tuple[tuple[float, ...], ...]
    bd: tuple[tuple[float, ...], ...]
    sensor_rows: tuple[int, ...]
    actuator_nonlinearity: Nonlinearity
    sensor_nonlinearity: Nonlinearity
    input_limit: tuple[float, ...]
    lag_samples: int
    dt_s: float
    #: Measurement noise per output channel (standard deviation: rad, rad/s).
    noise: tuple[float, ...]
    #: Prior of omega and of each theta: (centre, standard deviation).
    omega_prior: tuple[float, float]
    theta_prior: tuple[tuple[float, float], ...]
    #: Prior standard deviation of each gyro bias (rad/s) and its random walk (rad/s/sqrt s).
    bias_prior_rad_s: float = 0.01
    bias_walk: float = 1e-4
    #: Random walk of omega and theta per sqrt(s) (how fast they may drift unannounced).
    parameter_walk: float = 0.005
    #: Process noise of the plant state per sample (model error: rounding, the wire's
    #: float32), for angles and for rates.
    angle_process: float = 1e-6
    rate_process: float = 2e-5
    #: Whether omega is estimated (with one sensor only loop-gain products are identifiable:
    #: omega is then held at its prior centre and theta absorbs the sensor's gain).
    estimate_omega: bool = True
    #: Innovation test: window (samples with a measurement) and false-alarm probability.
    change_window: int = 10
    change_probability: float = 1e-6
    #: After a change is found, the test rests this many samples: what a change does to
    #: the channels it acts on only through the dynamics (motor 2 moving axis 1) is the
    #: filter's to absorb, not a second change.
    change_holdoff: int = 50
    #: A parameter is identified while its standard deviation is below this.
    identified_std: float = 0.03
    #: Parameters are kept in this range (a projection after each update): an effectiveness
    #: is at most 1 (healthy).
    parameter_range: tuple[float, float] = (0.05, 1.0)
    #: When the innovation test finds a change, each parameter's standard deviation grows to
    #: at least this (not to the prior: a value that did not change need not be learnt anew,
    #: and one that cannot be seen at rest would wander over the whole prior).
    change_std: float = 0.12


class FaultEstimator:
    """The EKF of the module docstring; feed it what the controller is fed."""

    def __init__(self, config: FaultEstimatorConfig) -> None:
        self.config = cfg = config
        self.ad = np.array(cfg.ad, dtype=float)
        self.bd = np.array(cfg.bd, dtype=float)
        self.n_x, self.n_u = self.bd.shape
        rows = cfg.sensor_rows
        self.n_y = len(rows)
        self._rate_channels = [i for i, s in enumerate(rows) if s in RATE_STATES]
        self.n_b = len(self._rate_channels)
        self._cam = rows.index(CAMERA_STATE_INDEX) if CAMERA_STATE_INDEX in rows else None
        self.i_omega = self.n_x
        self.i_theta = self.n_x + 1
        self.i_bias = self.i_theta + self.n_u
        self.n_z = self.i_bias + self.n_b
        self._limit = np.array(cfg.input_limit, dtype=float)
        self._g = cfg.actuator_nonlinearity
        self._f = cfg.sensor_nonlinearity
        self._r = np.diag(np.square(np.asarray(cfg.noise, dtype=float)))
        # H's constant part: each channel reads its state, a rate channel its bias too
        self._h0 = np.zeros((self.n_y, self.n_z))
        for i, s in enumerate(rows):
            self._h0[i, s] = 1.0
        for j, i in enumerate(self._rate_channels):
            self._h0[i, self.i_bias + j] = 1.0
        self._q = self._process_noise()
        self._prior_var = self._prior_variances()
        self.records = AppliedRecord(self.n_u)
        self._meas: dict[int, Vector] = {}
        self.z = np.zeros(self.n_z)
        self.z[self.i_omega] = cfg.omega_prior[0]
        self.z[self.i_theta : self.i_bias] = [c for c, _ in cfg.theta_prior]
        self.p = np.diag(self._prior_var)
        self.stamp: int | None = None  #: the stamp of the estimate (None: not started)
        self._started = False
        window = max(1, cfg.change_window)
        #: Per channel, the last ``window`` squared normalised innovations.
        self._nis: list[deque[float]] = [deque(maxlen=window) for _ in range(self.n_y)]
        self._nis_limit = float(scipy.stats.chi2.isf(cfg.change_probability, window))
        self._suspects = self._channel_parameters()
        self._resting = 0
        self.changes = 0  #: times the innovation test found the faults changed
        self.last_change: int | None = None  #: stamp of the last such finding
        self.unknown_commands = 0  #: samples predicted with a guessed command

    # -- set-up ----------------------------------------------------------------------
    def _channel_parameters(self) -> list[list[int]]:
        """Per output channel, the parameters a change of which shows first in it: the
        effectiveness of the motor that drives its axis (the input whose ``B`` column acts
        on that axis's rate), and for the camera channel its own sensor's too."""
        b = np.abs(self.bd)
        # what a motor drives within the sample, not what reaches the other axis through the
        # coupling in the same sample (the discrete Bd's fill-in)
        drives = b > 1e-2 * b.max(axis=0)
        axis_of = [0 if s < 2 else 1 for s in range(self.n_x)]
        out = []
        for i, s in enumerate(self.config.sensor_rows):
            params = [
                self.i_theta + j
                for j in range(self.n_u)
                if any(drives[r, j] and axis_of[r] == axis_of[s] for r in RATE_STATES)
            ]
            if i == self._cam and self.config.estimate_omega:
                params.append(self.i_omega)
            if not params:  # a channel no motor acts on alone: any of them
                params = list(range(self.i_theta, self.i_bias))
            out.append(params)
        return out

    def _process_noise(self) -> Matrix:
        cfg = self.config
        q = np.zeros(self.n_z)
        for s in range(self.n_x):
            q[s] = (cfg.rate_process if s in RATE_STATES else cfg.angle_process) ** 2
        walk = cfg.parameter_walk**2 * cfg.dt_s
        q[self.i_omega] = walk if cfg.estimate_omega else 0.0
        q[self.i_theta : self.i_bias] = walk
        q[self.i_bias :] = cfg.bias_walk**2 * cfg.dt_s
        return np.diag(q)

    def _prior_variances(self) -> Vector:
        cfg = self.config
        var = np.zeros(self.n_z)
        var[: self.n_x] = 1e-2
        var[self.i_omega] = cfg.omega_prior[1] ** 2 if cfg.estimate_omega else 0.0
        var[self.i_theta : self.i_bias] = [s**2 for _, s in cfg.theta_prior]
        var[self.i_bias :] = cfg.bias_prior_rad_s**2
        return var

    # -- inputs ----------------------------------------------------------------------
    def on_measurement(self, stamp: int, y: Vector) -> None:
        if self.stamp is not None and stamp <= self.stamp:
            return
        if bool(np.all(np.isfinite(y))):
            self._meas.setdefault(stamp, np.asarray(y, dtype=float))

    def on_echo(self, sample: int, age: int | None, u: Vector | None) -> None:
        self.records.on_echo(sample, age, u)

    def on_command(self, stamp: int, rows: NDArray[np.float64]) -> None:
        """The packet sent for ``stamp`` (torques per age, as sent)."""
        self.records.on_command(stamp, rows)

    def reset(self) -> None:
        """Start the plant state again from the next measurement; keep what was learnt of
        the faults (a silence of the link does not change them)."""
        self._meas.clear()
        self.records = AppliedRecord(self.n_u)
        self.stamp = None
        self._started = False
        for window in self._nis:
            window.clear()

    # -- the filter ------------------------------------------------------------------
    def step(self, sample: int) -> None:
        """Advance the estimate to stamp ``sample - lag`` (call once per tick, in order)."""
        target = sample - self.config.lag_samples
        if self.stamp is None:
            first = [t for t in self._meas if t <= target]
            if not first:
                return
            self._start(min(first))
        assert self.stamp is not None
        if target - self.stamp > 10 * self.records.history:
            self._start_at_target(target)
        while self.stamp < target:
            t = self.stamp + 1
            self._predict(t - 1)
            y = self._meas.pop(t, None)
            if y is not None:
                self._update(y)
            self.stamp = t
        if target % self.records.history == 0:
            self.records.prune(target - self.records.history)
            for key in [k for k in self._meas if k <= target]:
                del self._meas[key]

    def _start_at_target(self, target: int) -> None:
        """A gap longer than the record: begin again from the newest measurement."""
        newer = [t for t in self._meas if t <= target]
        self.stamp = None
        if newer:
            self._start(max(newer))

    def _start(self, stamp: int) -> None:
        """The plant state from one measurement (inverting the sensor model at the current
        fault estimate), its covariance from the noise and the parameters' uncertainty."""
        y = self._meas.pop(stamp)
        x = np.zeros(self.n_x)
        var = np.full(self.n_x, 1e-2)
        for i, s in enumerate(self.config.sensor_rows):
            x[s] = y[i]
            var[s] = self._r[i, i] + 1e-8
        for j, i in enumerate(self._rate_channels):
            s = self.config.sensor_rows[i]
            x[s] -= self.z[self.i_bias + j]
            var[s] += self.p[self.i_bias + j, self.i_bias + j]
        if self._cam is not None:
            omega = float(self.z[self.i_omega])
            x[CAMERA_STATE_INDEX] = invert(float(y[self._cam]), omega, self._f)
            slope = omega + self._f.gain if self._f.active else omega
            var[CAMERA_STATE_INDEX] += (x[CAMERA_STATE_INDEX] / max(slope, 1e-3)) ** 2 * self.p[
                self.i_omega, self.i_omega
            ]
        self.z[: self.n_x] = x
        params = self.p[self.n_x :, self.n_x :].copy()
        self.p = np.zeros((self.n_z, self.n_z))
        self.p[: self.n_x, : self.n_x] = np.diag(var)
        self.p[self.n_x :, self.n_x :] = params
        self.stamp = stamp
        self._started = True
        # a filter just started is far from the truth: that is no change of the faults
        self._resting = self.config.change_holdoff

    def _predict(self, t: int) -> None:
        """From stamp ``t`` to ``t + 1`` with the command applied at ``t``."""
        cmd = self.records.applied(t)
        u = np.minimum(np.maximum(cmd.u, -self._limit), self._limit)
        theta = self.z[self.i_theta : self.i_bias]
        g = self._g
        torque = theta * u + (g.apply(u) if g.active else 0.0)
        x = self.z[: self.n_x]
        f_mat = np.eye(self.n_z)
        f_mat[: self.n_x, : self.n_x] = self.ad
        f_mat[: self.n_x, self.i_theta : self.i_bias] = self.bd * u
        self.z[: self.n_x] = self.ad @ x + self.bd @ torque
        q = self._q
        if not cmd.known:
            self.unknown_commands += 1
            # the torque's uncertainty: d tau / d u = theta + g'(u)
            slope = theta + (g.gain * (np.cos(u) - u * np.sin(u)) if g.active else 0.0)
            spread = self.bd * (slope * cmd.spread)
            q = q.copy()
            q[: self.n_x, : self.n_x] += spread @ spread.T
        self.p = f_mat @ self.p @ f_mat.T + q

    def _update(self, y: Vector) -> None:
        h_mat = self._h0.copy()
        predicted = h_mat @ self.z
        cam = self._cam
        if cam is not None:
            v = float(self.z[CAMERA_STATE_INDEX])
            omega = float(self.z[self.i_omega])
            f = self._f
            fv = f.gain * v * math.cos(v) if f.active else 0.0
            df = f.gain * (math.cos(v) - v * math.sin(v)) if f.active else 0.0
            predicted[cam] = omega * v + fv
            h_mat[cam, CAMERA_STATE_INDEX] = omega + df
            h_mat[cam, self.i_omega] = v
        innovation = y - predicted
        ph = self.p @ h_mat.T
        s = h_mat @ ph + self._r
        try:
            s_inv = np.linalg.inv(s)
        except np.linalg.LinAlgError:
            return
        gain = ph @ s_inv
        self.z = self.z + gain @ innovation
        ikh = np.eye(self.n_z) - gain @ h_mat
        self.p = ikh @ self.p @ ikh.T + gain @ self._r @ gain.T  # Joseph form
        self.p = 0.5 * (self.p + self.p.T)
        lo, hi = self.config.parameter_range
        params = slice(self.i_omega, self.i_bias)
        self.z[params] = np.clip(self.z[params], lo, hi)
        self._test_innovation(innovation, s)

    def _test_innovation(self, innovation: Vector, s: Matrix) -> None:
        """Per channel, a windowed chi-square test of the normalised innovations: a channel
        whose innovations are too large for the filter's covariance says the faults that act
        on it changed (:meth:`_channel_parameters`); those parameters' covariance widens."""
        if self._resting > 0:
            self._resting -= 1
            return
        changed: set[int] = set()
        for i, window in enumerate(self._nis):
            window.append(float(innovation[i] ** 2 / s[i, i]))
            if len(window) == window.maxlen and sum(window) > self._nis_limit:
                changed.update(self._suspects[i])
        if not changed:
            return
        for window in self._nis:
            window.clear()
        self._resting = self.config.change_holdoff
        self.changes += 1
        self.last_change = self.stamp
        # forget part of what was learnt of those parameters, and their correlations
        floor = self.config.change_std**2
        for i in sorted(changed):
            var = max(float(self.p[i, i]), min(floor, float(self._prior_var[i])))
            self.p[i, :] = 0.0
            self.p[:, i] = 0.0
            self.p[i, i] = var

    # -- outputs ---------------------------------------------------------------------
    @property
    def estimate(self) -> FaultEstimate | None:
        """The estimate at :attr:`stamp` (None before the first measurement)."""
        if not self._started or self.stamp is None:
            return None
        std = np.sqrt(np.maximum(np.diag(self.p), 0.0))
        cfg = self.config
        theta = tuple(float(v) for v in self.z[self.i_theta : self.i_bias])
        theta_std = tuple(float(v) for v in std[self.i_theta : self.i_bias])
        omega_std = float(std[self.i_omega])
        limit = cfg.identified_std
        return FaultEstimate(
            stamp=self.stamp,
            omega=float(self.z[self.i_omega]),
            omega_std=omega_std,
            omega_estimated=cfg.estimate_omega,
            theta=theta,
            theta_std=theta_std,
            gyro_bias_rad_s=tuple(float(v) for v in self.z[self.i_bias :]),
            gyro_bias_std_rad_s=tuple(float(v) for v in std[self.i_bias :]),
            identified=(not cfg.estimate_omega or omega_std < limit)
            and all(s < limit for s in theta_std),
            changes=self.changes,
            last_change=self.last_change,
            unknown_commands=self.unknown_commands,
        )

    @property
    def state(self) -> Vector:
        """The plant state at :attr:`stamp`."""
        return self.z[: self.n_x].copy()
