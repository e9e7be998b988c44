r"""Beyond the paper: a Kalman filter (filterpy) on the estimator's input signals.

The 3 Hz Butterworth delays everything by ~75 ms, and the forces with it. This filter
models each input instead of only smoothing it:

* each mass-centre specific-force channel a_x, a_y, a_z: a locally linear signal,
  state [a, a'], with a' a random walk (white "jerk rate" of spectral density q_a).
  Its steady state is a type-2 loop: a ramp passes with zero steady lag, where the
  Butterworth lags it by 75 ms;
* theta_d: state [theta_d, theta_d', b], measured by the potentiometer (theta_d) and by
  the two IMUs' roll gyros (theta_d' + b: body minus chassis x rate), b the gyro-pair
  bias (random walk). The gyros carry the rate, so the filtered angle has no lag.

One filterpy ``KalmanFilter`` holds all nine states (block diagonal):
:meth:`SignalKalman.step` runs one sample with the actual dt (the node runs the same
predict and update in :mod:`.online_kernel`); offline :meth:`SignalKalman.run` runs
the same recursion over arrays, and ``smooth=True`` adds the Rauch-Tung-Striebel pass
(the offline zero-lag option).
"""
from __future__ import annotations

from dataclasses import dataclass

from filterpy.kalman import KalmanFilter
import numpy as np
import numpy.typing as npt

from ntv_estimation.errors import ConfigError

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class KalmanConfig:
    """Noise model; defaults from the paper's sensors (3DM-GX1, data/ipm.yaml) and the slalom."""

    accel_bandwidth_hz: float = 3.0      # steady-state bandwidth of each accel channel
    accel_noise_mps2: float = 0.05       # white part seen by the filter (noise + vibration)
    pot_noise_rad: float = 0.001         # potentiometer noise + quantisation
    gyro_noise_radps: float = 0.006      # difference of the two roll gyros, white part
    tilt_accel_radps2: float = 3.0       # driver's theta_d'' scale (random walk of the rate)
    gyro_bias_walk_radps: float = 1e-4   # per sqrt(s)

    def __post_init__(self) -> None:
        for name in ('accel_bandwidth_hz', 'accel_noise_mps2', 'pot_noise_rad',
                     'gyro_noise_radps', 'tilt_accel_radps2', 'gyro_bias_walk_radps'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f'{name} must be a finite number > 0, got {v}')

    @property
    def accel_q(self) -> float:
        # continuous white-noise spectral density on a'' giving that bandwidth:
        # for the CV model the steady-state loop has omega_n = (q / r_c)^(1/4)
        w = 2 * np.pi * self.accel_bandwidth_hz
        return self.accel_noise_mps2 ** 2 * 0.01 * w ** 4


def _blocks(dt: float, cfg: KalmanConfig) -> tuple[Array, Array]:
    """F, Q for one step of dt (discrete white-noise model of each block)."""
    f = np.eye(9)
    q = np.zeros((9, 9))
    qa = cfg.accel_q
    qcv = np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
    for c in range(3):
        i = 2 * c
        f[i, i + 1] = dt                                       # a_k+1 = a_k + dt a'_k
        q[i:i + 2, i:i + 2] = qa * qcv
    f[6, 7] = dt                                               # theta_k+1 = theta + dt theta'
    q[6:8, 6:8] = cfg.tilt_accel_radps2 ** 2 * qcv
    q[8, 8] = cfg.gyro_bias_walk_radps ** 2 * dt
    return f, q


class SignalKalman:
    """Kalman filter of [a_x, a_y, a_z, theta_d] with the gyro-rate aid."""

    def __init__(self, cfg: KalmanConfig | None = None, rate_hz: float = 100.0) -> None:
        self.cfg = cfg or KalmanConfig()
        self.kf = KalmanFilter(dim_x=9, dim_z=5)
        h = np.zeros((5, 9))
        h[0, 0] = h[1, 2] = h[2, 4] = 1.0
        h[3, 6] = 1.0
        h[4, 7] = h[4, 8] = 1.0
        self.kf.H = h
        # discrete measurement variance of the accel channels at the nominal rate
        ra = self.cfg.accel_noise_mps2 ** 2
        self.kf.R = np.diag([ra, ra, ra, self.cfg.pot_noise_rad ** 2,
                             self.cfg.gyro_noise_radps ** 2])
        self.rate_hz = float(rate_hz)
        self._dt_last = -1.0
        self.started = False

    def reset(self) -> None:
        self.started = False

    def _start(self, z: Array) -> None:
        x = np.zeros(9)
        x[[0, 2, 4, 6]] = z[:4]
        x[7] = z[4] if np.isfinite(z[4]) else 0.0
        self.kf.x = x
        self.kf.P = np.diag([0.1, 1.0, 0.1, 1.0, 0.1, 1.0, 1e-4, 0.01, 0.02 ** 2])
        self.started = True

    def _set_dt(self, dt: float) -> None:
        if dt != self._dt_last:
            self.kf.F, self.kf.Q = _blocks(dt, self.cfg)
            self._dt_last = dt

    def step(self, z: Array, dt: float) -> Array:
        """One sample z = [a_x, a_y, a_z, theta_d, theta_d_rate]; returns the 4 signals.

        ``theta_d_rate`` may be NaN (no gyro pair): then only the first four are used.
        """
        z = np.asarray(z, dtype=float)
        if not self.started:
            self._start(z)
            return self.output()
        self._set_dt(float(dt))
        self.kf.predict()                                      # x = Fx, P = FPF' + Q
        if np.isfinite(z[4]):
            self.kf.update(z)                                  # K = PH'(HPH' + R)^-1
        else:
            self.kf.update(z[:4], R=self.kf.R[:4, :4], H=self.kf.H[:4])
        return self.output()

    def output(self) -> Array:
        x = self.kf.x
        return np.array([x[0], x[2], x[4], x[6]], dtype=float).ravel()

    def run(self, z: Array, dt: float, smooth: bool = False) -> Array:
        """Offline over (N, 5) measurements at a fixed dt; (N, 4) filtered signals."""
        z = np.asarray(z, dtype=float)
        self.reset()
        self._start(z[0])
        self._set_dt(float(dt))
        zs = [row if np.all(np.isfinite(row)) else None for row in z]
        zs[0] = None                                           # the start already used it
        means, covs, _, _ = self.kf.batch_filter(zs)
        if smooth:
            means, covs, _, _ = self.kf.rts_smoother(means, covs)
        x = np.asarray(means)[:, :, 0] if np.asarray(means).ndim == 3 else np.asarray(means)
        return x[:, [0, 2, 4, 6]]
