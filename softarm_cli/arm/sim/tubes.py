"""The rubbertuator pairs of the simulated SoftArm: pure Python/numpy, no MuJoCo, no clock.

One agonist/antagonist pair per joint drives a chain over a sprocket (paper section
II, Fig. 2). The caller advances the model in explicit time increments (s), so it
can be tested without a physics engine. The per-control-period path works on plain
Python floats: with five joints that is several times faster than numpy's per-call
overhead, and it runs 100 times per simulated second.

Pressure path of one joint, tube 1 (tube 2 always gets ``total - p``):

    command (psi, quantised) -> servo valve, first-order lag (valve_time_constant_s)
      -> Prandtl-Ishlinskii operator: elastic part + play elements    (hysteresis, Fig. 4)
      -> + creep modes, exponential towards a share of the deviation (relaxation, Fig. 5)
         from the balanced pressure total/2
      -> + thermal offset of the warmed tubes                          (drift, Fig. 6)
      = effective tube-1 pressure p_e; tube 2 gets total - p_e.

Joint torque from eq. (2), F = P D^2 (a (1 - eps)^2 - b) (P in Pa, D in m, F in N),
with the contraction ratios eps_1 = eps_0 + r theta / L and eps_2 = eps_0 - r theta / L
(the arc r theta taken up by tube 1 and paid out by tube 2, theta in rad; eq. (1) of
the paper writes the same relation with theta in turns), clipped to 0 .. eps_z,
where eps_z = 1 - sqrt(b / a) is the contraction at which a tube stops pulling:

    tau(theta) = r (F_1 - F_2) (1 - softening_per_c * temperature rise)     (N m)

``linearised`` also returns d tau / d theta so the physics can apply the local
linearisation inside MuJoCo's own loop (see ``arm.py``); ``advance_linearised`` is one
control period and that linearisation in a single pass, the physics loop's call. Every
path (a period, a closed-form rest, a reset, the torque alone) runs the laws in one
method, ``_step``.

Heating: every change of a tube's pressure warms that joint's tubes by
heating_c_per_psi per psi, less as the rise nears max_rise_c; they cool towards
ambient with cooling_time_constant_s. Creep and cooling rates are multiplied by
settle.time_scale; heating is per psi and does not scale.

Temperature and creep (time-temperature superposition, WLF): rubber's relaxation
times shorten as it warms. A joint whose tubes are T deg C above ambient creeps with
time constants tau_m * a_T, where

    log10 a_T = -C1 * dT / (C2 + dT),   C1 = c1_g * c2_g / (c2_g + T_amb - T_g),
                                        C2 = c2_g + T_amb - T_g,

the Williams-Landel-Ferry equation re-referenced from the glass transition T_g
(c1_g = relaxation.wlf_c1, c2_g = relaxation.wlf_c2_c) to room temperature. Warm
tubes (in use) creep faster; after a rest they are back at ambient and creep at the
configured time constants. See docs/plant.md.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from softarm_cli.config import Config

PA_PER_PSI = 6894.757293168


class TubeModel:
    """State and laws of the five rubbertuator pairs.

    Pressures are psi, angles rad, torques N m, temperatures deg C. Nothing here
    blocks or reads a clock. State lives in plain lists (one entry per joint); the
    ``*_psi`` / ``temperature_c`` accessors return numpy copies.
    """

    def __init__(self, cfg: Config) -> None:
        act, hyst, rel, dr = cfg.actuator, cfg.hysteresis, cfg.relaxation, cfg.drift
        self.n = 5
        self.total = [float(x) for x in cfg.arm.total_pressure_psi]
        r = [x * 1e-3 for x in act.sprocket_radius_mm]
        d = [x * 1e-3 for x in act.tube_diameter_mm]
        length = [x * 1e-3 for x in act.tube_length_mm]
        self.r_m = r
        self.k = [ri / li for ri, li in zip(r, length)]  # d eps / d theta, 1/rad
        self.a = float(act.force_a)
        self.b = float(act.force_b)
        self.eps0 = float(act.contraction_at_zero)
        # contraction at which eq. (2) stops pulling; a tube cannot push
        self.eps_z = 1.0 - math.sqrt(self.b / self.a) if self.a > 0 else 0.0
        # N per psi of tube pressure; times the eq. (2) bracket gives the pull
        self.n_per_psi = [PA_PER_PSI * di * di for di in d]
        self.valve_tau_s = float(act.valve_time_constant_s)

        self.play_r: list[float] = [float(x) for x in hyst.play_half_width_psi] \
            if hyst.enabled else []
        self.play_w: list[float] = [float(x) for x in hyst.play_weight] if hyst.enabled else []
        self.elastic_w = 1.0 - sum(self.play_w)

        self.creep_f: list[float] = [float(x) for x in rel.fraction] if rel.enabled else []
        self.creep_tau_s: list[float] = [float(x) for x in rel.time_constant_s] \
            if rel.enabled else []
        # WLF constants re-referenced from the glass transition to room temperature
        c2 = float(rel.wlf_c2_c) + float(cfg.drift.ambient_c) - float(rel.glass_transition_c)
        self.wlf_c1 = float(rel.wlf_c1) * float(rel.wlf_c2_c) / c2 if rel.wlf_c1 > 0 else 0.0
        self.wlf_c2 = c2

        on = bool(dr.enabled)
        self.ambient_c = float(dr.ambient_c)
        self.heat_c_per_psi = float(dr.heating_c_per_psi) if on else 0.0
        self.max_rise_c = float(dr.max_rise_c)
        self.cool_tau_s = float(dr.cooling_time_constant_s) if on else math.inf
        self.offset_psi_per_c = float(dr.offset_psi_per_c) if on else 0.0
        self.softening_per_c = float(dr.softening_per_c) if on else 0.0
        self.time_scale = float(cfg.settle.time_scale)

        self._dt = -1.0
        self._shift_rise = [0.0] * self.n  # the rise each joint's creep decays were made for
        self._joint_creep_d: list[list[float]] = [[] for _ in range(self.n)]
        self.reset(cfg.arm.home_pressure_psi)

    # ------------------------------------------------------------------ state

    def reset(self, pressures_psi: Sequence[float]) -> None:
        """Put every state at rest at ``pressures_psi`` (tube 1, psi): cool, fully crept."""
        p = [float(x) for x in pressures_psi]
        self.cmd = list(p)
        self.valve = list(p)
        self.play = [[x] * len(self.play_r) for x in p]
        self.hyst = list(p)
        self.creep = [[f * (x - t / 2) for f in self.creep_f] for x, t in zip(p, self.total)]
        self.rise = [0.0] * self.n
        self.eff = [0.0] * self.n
        # a hold of no duration changes no state (every creep mode is at its goal) and
        # computes the effective pressures
        self._step(0.0, 1.0, [[1.0] * len(self.creep_f)] * self.n)

    def replace_pair(self, joint: int, force_scale: float) -> None:
        """Joint ``joint``'s (1-5) tube pair replaced by one that pulls ``force_scale``
        times as hard per psi (eq. 2's force per psi: a stiffer rubber), fresh and cool:
        its rise above ambient goes to 0. The hysteresis and creep states stay (they are
        the valve's and the command's history as much as the rubber's)."""
        j = int(joint) - 1
        self.n_per_psi[j] *= float(force_scale)
        self.rise[j] = 0.0
        self._shift_rise[j] = math.nan  # the joint's creep decays follow the new rise

    def set_command(self, pressures_psi: Sequence[float]) -> None:
        """The pressure the valves now aim for, tube 1 per joint (psi)."""
        self.cmd = [float(x) for x in pressures_psi]

    @property
    def command_psi(self) -> np.ndarray:
        return np.array(self.cmd)

    @property
    def valve_psi(self) -> np.ndarray:
        """Pressure the valves deliver to tube 1 now (psi)."""
        return np.array(self.valve)

    @property
    def hysteresis_psi(self) -> np.ndarray:
        """Output of the Prandtl-Ishlinskii operator (psi)."""
        return np.array(self.hyst)

    def effective_psi(self) -> np.ndarray:
        """Effective tube-1 pressure per joint (psi): after hysteresis, creep and heat."""
        return np.array(self.eff)

    def temperature_c(self) -> np.ndarray:
        """Tube temperature per joint (both tubes of a joint share one), deg C."""
        return self.ambient_c + np.array(self.rise)

    # -------------------------------------------------------------- dynamics

    def shift_factor(self, rise_c: float) -> float:
        """WLF a_T of tubes rise_c deg C above ambient: creep times are tau * a_T."""
        if self.wlf_c1 == 0.0:
            return 1.0
        return 10.0 ** (-self.wlf_c1 * rise_c / (self.wlf_c2 + rise_c))

    def _decays(self, dt_s: float) -> None:
        if dt_s == self._dt:
            return
        self._dt = dt_s
        s = self.time_scale
        self._valve_a = 1.0 - math.exp(-dt_s / self.valve_tau_s) if self.valve_tau_s > 0 else 1.0
        self._creep_d = [math.exp(-dt_s * s / tau) for tau in self.creep_tau_s]
        self._cool_d = math.exp(-dt_s * s / self.cool_tau_s)
        self._shift_rise = [math.nan] * self.n  # the per-joint decays are stale

    def _step(self, valve_frac: float | None, cool_d: float = 1.0,
              creep_d: list[list[float]] | None = None, theta: Sequence[float] | None = None,
              affine: bool = True) -> tuple[list[float], list[float]] | None:
        """The one place the tube laws run: advance every joint, then (with ``theta``, rad)
        linearise its torque there. Pure; blocks for the computation only.

        ``valve_frac``: the share of the gap to the command the valve closes (None: no
        advance, only the torque). ``creep_d``: each joint's creep decays over the
        interval; None means one control period (``_decays`` set its constants), where
        the WLF-shifted decays are cached per joint and a valve within 1e-7 psi of its
        command snaps onto it. ``cool_d``: the cooling decay of the interval.
        With ``theta`` returns (c, tau') per joint, tau(theta) ~= c + tau' theta about
        theta (N m, N m/rad), or with ``affine=False`` (tau, tau') at theta.

        It runs 100 times per simulated second for all five joints, so it works on
        locals and plain floats with no per-joint calls; each joint's laws depend on
        that joint alone, so advancing and linearising joint by joint gives what
        advancing all, then linearising all would.
        """
        n = self.n
        advance = valve_frac is not None
        if advance:
            cmd, valve, hyst, play, creep, rise_l = (self.cmd, self.valve, self.hyst, self.play,
                                                     self.creep, self.rise)
            total, eff = self.total, self.eff
            play_r, play_w, elastic_w = self.play_r, self.play_w, self.elastic_w
            n_play = len(play_r)
            creep_f = self.creep_f
            n_creep = len(creep_f)
            heat, max_rise = self.heat_c_per_psi, self.max_rise_c
            offset = self.offset_psi_per_c
            period = creep_d is None
            if period:
                shift_rise, joint_d, base_d = (self._shift_rise, self._joint_creep_d,
                                               self._creep_d)
        if theta is not None:
            out_c = [0.0] * n
            out_d = [0.0] * n
            eff, rise_l, total = self.eff, self.rise, self.total
            k_l, npp_l, r_l = self.k, self.n_per_psi, self.r_m
            c0 = 1.0 - self.eps0
            cz = 1.0 - self.eps_z
            a, b = self.a, self.b
            softening = self.softening_per_c
        for j in range(n):
            if advance:
                # valve lag
                gap = cmd[j] - valve[j]
                if period and -1e-7 < gap < 1e-7:
                    # the valve has arrived (far below one command step): the plays rest
                    valve[j] = cmd[j]
                    step = gap
                else:
                    step = gap * valve_frac
                    valve[j] += step
                rise = rise_l[j]
                if period:
                    # creep decays at this temperature (WLF), recomputed when the rise
                    # moved by more than 0.01 deg C (a_T by ~0.05 %)
                    if not abs(rise - shift_rise[j]) < 0.01:
                        a_t = self.shift_factor(rise)
                        joint_d[j] = [d ** (1.0 / a_t) for d in base_d]
                        shift_rise[j] = rise
                    cd = joint_d[j]
                else:
                    cd = creep_d[j]
                # Prandtl-Ishlinskii: elastic part plus the play elements
                if step != 0.0:
                    v = valve[j]
                    y = elastic_w * v
                    zj = play[j]
                    for i in range(n_play):
                        zi = zj[i]
                        ri = play_r[i]
                        if zi < v - ri:
                            zi = v - ri
                            zj[i] = zi
                        elif zi > v + ri:
                            zi = v + ri
                            zj[i] = zi
                        y += play_w[i] * zi
                    hyst[j] = y
                else:
                    y = hyst[j]
                # heating by the pressure change, then cooling
                if step != 0.0 and heat > 0.0 and rise < max_rise:
                    rise += heat * abs(step) * (1.0 - rise / max_rise)
                rise *= cool_d
                rise_l[j] = rise
                # creep towards a share of the deviation from the balanced pressure
                cj = creep[j]
                tj = total[j]
                dev = y - 0.5 * tj
                for m in range(n_creep):
                    goal = creep_f[m] * dev
                    cj[m] = goal + (cj[m] - goal) * cd[m]
                p = y + sum(cj) + offset * rise
                if p < 0.0:
                    p = 0.0
                if tj < p:
                    p = tj
                eff[j] = p
            if theta is not None:
                # eq. (2) for both tubes at theta
                p1 = eff[j]
                k = k_l[j]
                th = theta[j]
                kt = k * th
                # c = 1 - eps; outside 0 <= eps <= eps_z a tube's pull no longer changes
                c1 = c0 - kt
                c2 = c0 + kt
                d1 = d2 = 1.0
                if c1 < cz:
                    c1, d1 = cz, 0.0
                elif c1 > 1.0:
                    c1, d1 = 1.0, 0.0
                if c2 < cz:
                    c2, d2 = cz, 0.0
                elif c2 > 1.0:
                    c2, d2 = 1.0, 0.0
                npp = npp_l[j]
                s1 = p1 * npp
                s2 = (total[j] - p1) * npp
                soft = 1.0 - softening * rise_l[j]
                if not soft > 0.5:
                    soft = 0.5
                soft = r_l[j] * soft
                tau = soft * (s1 * (a * c1 * c1 - b) - s2 * (a * c2 * c2 - b))
                # dF1/dtheta = -2 a c1 k s1, dF2/dtheta = +2 a c2 k s2
                dtau = -soft * 2.0 * a * k * (s1 * c1 * d1 + s2 * c2 * d2)
                out_c[j] = tau - dtau * th if affine else tau
                out_d[j] = dtau
        if theta is not None:
            return out_c, out_d
        return None

    def advance(self, dt_s: float) -> None:
        """One control period of dt_s seconds: valve lag, hysteresis, creep, heating, cooling."""
        self._decays(dt_s)
        self._step(self._valve_a, self._cool_d)

    def advance_linearised(self, dt_s: float,
                           theta_rad: Sequence[float]) -> tuple[list[float], list[float]]:
        """``advance(dt_s)``, then ``linearised(theta_rad)``, in one pass (the physics loop's
        call: one per control period)."""
        self._decays(dt_s)
        return self._step(self._valve_a, self._cool_d, theta=theta_rad)

    def advance_slow(self, duration_s: float) -> None:
        """Hold the present command for duration_s seconds, in closed form (any length).

        The valve reaches the command (its lag is negligible against a rest), the
        hysteresis takes the final input (it is rate-independent), creep and cooling
        decay exponentially over the whole interval; as the tubes cool, their creep
        slows (WLF), so each joint's creep decays by exp(-(s / tau) * integral of
        dt / a_T(rise(t))) with rise(t) = rise_0 exp(-s t / tau_cool), the integral by
        16-point Gauss-Legendre. The cost does not depend on duration_s.
        """
        s = self.time_scale
        frac = 1.0 - math.exp(-duration_s / self.valve_tau_s) if self.valve_tau_s > 0 else 1.0
        co = math.exp(-duration_s * s / self.cool_tau_s)
        nodes, weights = np.polynomial.legendre.leggauss(16)
        t = 0.5 * duration_s * (nodes + 1.0)
        creep_d = []
        for j in range(self.n):
            rise_t = self.rise[j] * np.exp(-t * s / self.cool_tau_s)
            a_t = np.array([self.shift_factor(float(r)) for r in rise_t])
            held = 0.5 * duration_s * float(np.dot(weights, 1.0 / a_t))  # s at ambient pace
            creep_d.append([math.exp(-held * s / tau) for tau in self.creep_tau_s])
        self._step(frac, co, creep_d)
        self._shift_rise = [math.nan] * self.n

    # ----------------------------------------------------------------- torque

    def linearised(self, theta_rad: Sequence[float]) -> tuple[list[float], list[float]]:
        """(c, tau') per joint with tau(theta) ~= c + tau' theta about theta_rad (N m, N m/rad)."""
        return self._step(None, theta=theta_rad)

    def torque(self, theta_rad: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """Torque tau (N m) of eq. (2) at angles theta (rad), and d tau / d theta (N m/rad)."""
        tau, dtau = self._step(None, theta=[float(x) for x in theta_rad], affine=False)
        return np.array(tau), np.array(dtau)

    def stiffness(self, theta_rad: Sequence[float]) -> np.ndarray:
        """-d tau / d theta at theta (N m/rad): the tubes' restoring stiffness."""
        return -self.torque(theta_rad)[1]
