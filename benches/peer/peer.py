"""A per-run numba peer of forcesweep's default scenario (MODEL.md), written
the way a careful Monte Carlo script would be: one run per call of a
`@njit` function, scalar float64, no fused multiply-add (numba's default,
`fastmath=False`), the joint reference tabulated once for the study as
forcesweep does.

It does the work of one forcesweep run of `benches/speed.toml`: the hybrid
law at T_c = 1 ms, two RK4 steps per period for 10 s, the sensor's two
standard normals per sample (stiffness noise sigma_k = 500 N/m), the wall, the
engagement latch, the divergence test and every metric of MODEL.md on the
integrator grid.

    python peer.py study --runs 2000            # runs/s of a 2000-run study
    python peer.py check --forcesweep BIN       # metrics against `forcesweep simulate`

`benches/peer/compare.sh` installs numba (requirements.txt) and times this
peer against `forcesweep run benches/speed.toml --threads 1` on each SIMD path.
"""

import argparse
import math
import subprocess
import sys
import time

import numpy as np
from numba import njit

# MODEL.md's defaults (the plant is the controller's model).
GRAV = 9.81
A3 = 1.0
M2 = 1.0
M3 = 1.0
BDAMP = 0.1
X_WALL = 0.6005
C_WALL = 1.0
F_D = 40.0
K_MODEL = 60000.0
X0 = 0.4005
L_APP = 0.2
LAM = 10.0
Y0 = 0.6
AMP = 0.4
OMEGA = 1.0
T_C = 1e-3
SUBSTEPS = 2
DURATION = 10.0
OMEGA_N = 50.0
ZETA = 1.0
KFP = 0.5
KFI = 0.5
KFD = 50.0
THRESHOLD = 0.5
SIGMA_F = 0.0
BIAS = 0.0
N_ENGAGE = 1
BAND = 0.02 * F_D
SS_WINDOW = 2.0
JOINT_SKIP = 0.5
J3_TOL = 0.1 * math.pi / 180.0

METRICS = [
    "contact_time",
    "engage_time",
    "rise_time",
    "peak_force",
    "overshoot_pct",
    "settling_time",
    "ss_error_mean",
    "ss_error_rms",
    "ss_error_max_abs",
    "joint1_error_max_deg",
    "joint2_error_max_mm",
    "joint3_error_max_deg",
    "joint3_settle_time",
    "contact_losses",
    "diverged",
]


@njit(cache=True)
def solve3(a, b):
    """x with a x = b, by Cramer's rule (a 3x3 array, b a 3-vector)."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    x = np.empty(3)
    x[0] = (b[0] * c00 + b[1] * (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) + b[2] * (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1])) / det
    x[1] = (b[0] * c01 + b[1] * (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) + b[2] * (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2])) / det
    x[2] = (b[0] * c02 + b[1] * (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) + b[2] * (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0])) / det
    return x


@njit(cache=True)
def reference(n_grid, h):
    """The joint reference (q, q', q'') at every grid point: IK of the task
    reference, q' = J^-1 v, q'' = J^-1 (a - J' q')."""
    out = np.empty((n_grid, 3, 3))
    delta = F_D / K_MODEL
    jac = np.empty((3, 3))
    jd = np.empty((3, 3))
    for n in range(n_grid):
        t = n * h
        e = math.exp(-LAM * t)
        p = np.array([X0 + (L_APP + delta) * (1.0 - e), Y0 + AMP * math.sin(OMEGA * t), 0.0])
        v = np.array([(L_APP + delta) * LAM * e, AMP * OMEGA * math.cos(OMEGA * t), 0.0])
        a = np.array([-(L_APP + delta) * LAM * LAM * e, -AMP * OMEGA * OMEGA * math.sin(OMEGA * t), 0.0])
        wx = p[0] - A3 * math.cos(p[2])
        wy = p[1] - A3 * math.sin(p[2])
        th1 = math.atan2(wx, -wy)
        d2 = math.hypot(wx, wy)
        th3 = p[2] - th1
        s1, c1 = math.sin(th1), math.cos(th1)
        s13, c13 = math.sin(th1 + th3), math.cos(th1 + th3)
        jac[0, 0] = -A3 * s13 + d2 * c1
        jac[0, 1] = s1
        jac[0, 2] = -A3 * s13
        jac[1, 0] = A3 * c13 + d2 * s1
        jac[1, 1] = -c1
        jac[1, 2] = A3 * c13
        jac[2, 0] = 1.0
        jac[2, 1] = 0.0
        jac[2, 2] = 1.0
        qd = solve3(jac, v)
        w13 = qd[0] + qd[2]
        jd[0, 0] = -A3 * c13 * w13 + qd[1] * c1 - d2 * s1 * qd[0]
        jd[0, 1] = c1 * qd[0]
        jd[0, 2] = -A3 * c13 * w13
        jd[1, 0] = -A3 * s13 * w13 + qd[1] * s1 + d2 * c1 * qd[0]
        jd[1, 1] = s1 * qd[0]
        jd[1, 2] = -A3 * s13 * w13
        jd[2, 0] = 0.0
        jd[2, 1] = 0.0
        jd[2, 2] = 0.0
        rhs = np.empty(3)
        for i in range(3):
            rhs[i] = a[i] - (jd[i, 0] * qd[0] + jd[i, 1] * qd[1] + jd[i, 2] * qd[2])
        qdd = solve3(jac, rhs)
        out[n, 0, 0], out[n, 0, 1], out[n, 0, 2] = th1, d2, th3
        out[n, 1, :] = qd
        out[n, 2, :] = qdd
    return out


@njit(cache=True, inline="always")
def model_terms(q0, q1, q2, w1, v2, w3):
    """sin/cos of the pose, the mass matrix D (upper triangle), C and G."""
    s1, c1 = math.sin(q0), math.cos(q0)
    s3, c3 = math.sin(q2), math.cos(q2)
    s13, c13 = math.sin(q0 + q2), math.cos(q0 + q2)
    m = M2 + M3
    m3a3 = M3 * A3
    cross = m3a3 * q1 * s3
    d11 = m * q1 * q1 + m3a3 * A3 - 2.0 * cross
    d12 = -(m3a3 * c3)
    d13 = m3a3 * A3 - cross
    d22 = m
    d23 = d12
    d33 = m3a3 * A3
    cc1 = 2.0 * m * q1 * v2 * w1 - 2.0 * m3a3 * s3 * v2 * w1 - m3a3 * q1 * c3 * w3 * (2.0 * w1 + w3)
    cc2 = m3a3 * s3 * (w1 + w3) * (w1 + w3) - m * q1 * w1 * w1
    cc3 = m3a3 * w1 * (q1 * c3 * w1 - 2.0 * s3 * v2)
    g3 = GRAV * M3 * A3 * c13
    g1 = GRAV * m * q1 * s1 + g3
    g2 = -(GRAV * m * c1)
    return s1, c1, s13, c13, d11, d12, d13, d22, d23, d33, cc1, cc2, cc3, g1, g2, g3


@njit(cache=True, inline="always")
def rows(s1, c1, s13, c13, q1):
    """The Jacobian's x and y rows and the wall penetration at a pose."""
    return (-A3 * s13 + q1 * c1, s1, -A3 * s13, A3 * c13 + q1 * s1, -c1, A3 * c13, A3 * c13 + q1 * s1 - X_WALL)


@njit(cache=True, inline="always")
def accel_from(s1, c1, s13, c13, d11, d12, d13, d22, d23, d33, cc1, cc2, cc3, g1, g2, g3, q1, w1, v2, w3, u0, u1, u2, k):
    """(q'', penetration) of the plant from its model terms at a state."""
    jx0, jx1, jx2, jy0, jy1, jy2, pen = rows(s1, c1, s13, c13, q1)
    fx = 0.0
    fy = 0.0
    if pen > 0.0:
        fx = -(k * pen)
        fy = -(C_WALL * (jy0 * w1 + jy1 * v2 + jy2 * w3))
    r0 = u0 - BDAMP * w1 + jx0 * fx + jy0 * fy - cc1 - g1
    r1 = u1 - BDAMP * v2 + jx1 * fx + jy1 * fy - cc2 - g2
    r2 = u2 - BDAMP * w3 + jx2 * fx + jy2 * fy - cc3 - g3
    a11 = d22 * d33 - d23 * d23
    a12 = d13 * d23 - d12 * d33
    a13 = d12 * d23 - d13 * d22
    a22 = d11 * d33 - d13 * d13
    a23 = d12 * d13 - d11 * d23
    a33 = d11 * d22 - d12 * d12
    inv = 1.0 / (d11 * a11 + d12 * a12 + d13 * a13)
    return (
        (a11 * r0 + a12 * r1 + a13 * r2) * inv,
        (a12 * r0 + a22 * r1 + a23 * r2) * inv,
        (a13 * r0 + a23 * r1 + a33 * r2) * inv,
        pen,
    )


@njit(cache=True, inline="always")
def accel(q0, q1, q2, w1, v2, w3, u0, u1, u2, k):
    """(q'', penetration) of the plant at a state under torque u."""
    s1, c1, s13, c13, d11, d12, d13, d22, d23, d33, cc1, cc2, cc3, g1, g2, g3 = model_terms(q0, q1, q2, w1, v2, w3)
    return accel_from(s1, c1, s13, c13, d11, d12, d13, d22, d23, d33, cc1, cc2, cc3, g1, g2, g3, q1, w1, v2, w3, u0, u1, u2, k)


@njit(cache=True, inline="always")
def cross_at(t0, v0, t1, v1, level):
    """Time where the segment (t0, v0)-(t1, v1) reaches level."""
    if v1 == v0:
        return t1
    return min(max(t0 + (t1 - t0) * (level - v0) / (v1 - v0), t0), t1)


@njit(cache=True)
def simulate(k, sigma_k, seed, ref, out):
    """One run on a wall of stiffness k with stiffness noise sigma_k; its
    metrics into out (NaN where a metric has no value)."""
    np.random.seed(seed)
    h = T_C / SUBSTEPS
    n_last = int(round(DURATION / T_C)) * SUBSTEPS
    samples = n_last // SUBSTEPS
    ss_start = min(max(math.ceil((n_last * h - SS_WINDOW) / h - 1e-9), 0), n_last)
    joint_start = max(math.ceil(JOINT_SKIP / h - 1e-9), 0)
    kp = OMEGA_N * OMEGA_N
    kd = 2.0 * ZETA * OMEGA_N

    q0, q1, q2 = ref[0, 0, 0], ref[0, 0, 1], ref[0, 0, 2]
    w1, v2, w3 = ref[0, 1, 0], ref[0, 1, 1], ref[0, 1, 2]
    u0 = u1 = u2 = 0.0
    above = 0
    engaged = False
    integral = 0.0

    # Metrics state.
    nan = np.nan
    contact_time = nan
    engage_time = nan
    rise_at = nan
    in_contact = False
    losses = 0
    in_band = False
    band_entry = 0.0
    j3_in = False
    j3_entry = 0.0
    peak = 0.0
    ss_sum = 0.0
    ss_sq = 0.0
    ss_max = 0.0
    ss_n = 0
    jm0 = jm1 = jm2 = 0.0
    t_prev = pen_prev = f_prev = e3_prev = 0.0
    diverged = False

    n = 0
    while n <= n_last:
        kk = n // SUBSTEPS
        if n % SUBSTEPS == 0 and kk < samples:
            # A control sample: the sensor, the latch, the hybrid law.
            zk = np.random.standard_normal()
            zf = np.random.standard_normal()  # the force noise's draw (sigma_f = 0)
            s1, c1, s13, c13, d11, d12, d13, d22, d23, d33, cc1, cc2, cc3, g1, g2, g3 = model_terms(
                q0, q1, q2, w1, v2, w3
            )
            jx0, jx1, jx2, jy0, jy1, jy2, pen = rows(s1, c1, s13, c13, q1)
            spring = 0.0
            fhy = 0.0
            if pen > 0.0:
                spring = -((k + sigma_k * zk) * pen)
                fhy = -(C_WALL * (jy0 * w1 + jy1 * v2 + jy2 * w3))
            fhx = spring + SIGMA_F * zf + BIAS
            if not engaged:
                above = above + 1 if abs(fhx) > THRESHOLD else 0
                if above >= N_ENGAGE:
                    engaged = True
                    engage_time = kk * T_C
            r = ref[n]
            y0 = r[2, 0] + kd * (r[1, 0] - w1) + kp * (r[0, 0] - q0)
            y1 = r[2, 1] + kd * (r[1, 1] - v2) + kp * (r[0, 1] - q1)
            y2 = r[2, 2] + kd * (r[1, 2] - w3) + kp * (r[0, 2] - q2)
            u0 = d11 * y0 + d12 * y1 + d13 * y2 + cc1 + g1
            u1 = d12 * y0 + d22 * y1 + d23 * y2 + cc2 + g2
            u2 = d13 * y0 + d23 * y1 + d33 * y2 + cc3 + g3
            if engaged:
                ef = F_D + fhx
                integral += ef * T_C
                fux = -fhx + KFP * ef + KFI * integral - KFD * (jx0 * w1 + jx1 * v2 + jx2 * w3)
                fuy = -fhy
                u0 += jx0 * fux + jy0 * fuy
                u1 += jx1 * fux + jy1 * fuy
                u2 += jx2 * fux + jy2 * fuy

            # Stage 1 of this sample's first step, from the same terms.
            a0, a1, a2, pen = accel_from(s1, c1, s13, c13, d11, d12, d13, d22, d23, d33, cc1, cc2, cc3, g1, g2, g3,
                                         q1, w1, v2, w3, u0, u1, u2, k)
        else:
            # Stage 1 at this grid point: its acceleration and penetration.
            a0, a1, a2, pen = accel(q0, q1, q2, w1, v2, w3, u0, u1, u2, k)

        # The divergence test, then the metrics at grid point n.
        ok = (
            abs(q0) < math.inf
            and abs(q2) < math.inf
            and q1 >= 0.05
            and q1 <= 5.0
            and abs(w1) <= 1e3
            and abs(v2) <= 1e3
            and abs(w3) <= 1e3
            and pen <= 0.05
            and abs(pen) < math.inf
        )
        if not ok:
            diverged = True
            break
        t = n * h
        f = k * pen if k * pen > 0.0 else 0.0
        r = ref[n]
        e0, e1, e2 = q0 - r[0, 0], q1 - r[0, 1], q2 - r[0, 2]
        e3 = abs(e2)
        if n == 0:
            t_prev, pen_prev, f_prev, e3_prev = t, pen, f, e3
        touching = pen > 0.0
        if touching and not in_contact:
            if math.isnan(contact_time):
                contact_time = cross_at(t_prev, pen_prev, t, pen, 0.0) if pen_prev <= 0.0 else t
            in_contact = True
        elif not touching and in_contact:
            losses += 1
            in_contact = False
        if not math.isnan(contact_time):
            if math.isnan(rise_at) and f >= 0.9 * F_D:
                rise_at = max(cross_at(t_prev, f_prev, t, f, 0.9 * F_D), contact_time)
            inside = abs(f - F_D) <= BAND
            if inside and not in_band:
                level = F_D - BAND if f_prev < F_D else F_D + BAND
                band_entry = max(cross_at(t_prev, f_prev, t, f, level), contact_time)
            in_band = inside
        j3_inside = e3 <= J3_TOL
        if j3_inside and not j3_in:
            j3_entry = 0.0 if n == 0 else cross_at(t_prev, e3_prev, t, e3, J3_TOL)
        j3_in = j3_inside
        peak = max(f, peak)
        if n >= ss_start:
            e = f - F_D
            ss_sum += e
            ss_sq += e * e
            ss_max = max(abs(e), ss_max)
            ss_n += 1
        if n >= joint_start:
            jm0 = max(abs(e0), jm0)
            jm1 = max(abs(e1), jm1)
            jm2 = max(abs(e2), jm2)
        t_prev, pen_prev, f_prev, e3_prev = t, pen, f, e3
        if n == n_last:
            break

        # One RK4 step of h under the held torque.
        b0, b1, b2, _ = accel(q0 + 0.5 * h * w1, q1 + 0.5 * h * v2, q2 + 0.5 * h * w3,
                              w1 + 0.5 * h * a0, v2 + 0.5 * h * a1, w3 + 0.5 * h * a2, u0, u1, u2, k)
        kb = (w1 + 0.5 * h * a0, v2 + 0.5 * h * a1, w3 + 0.5 * h * a2)
        c0, c1_, c2, _ = accel(q0 + 0.5 * h * kb[0], q1 + 0.5 * h * kb[1], q2 + 0.5 * h * kb[2],
                               w1 + 0.5 * h * b0, v2 + 0.5 * h * b1, w3 + 0.5 * h * b2, u0, u1, u2, k)
        kc = (w1 + 0.5 * h * b0, v2 + 0.5 * h * b1, w3 + 0.5 * h * b2)
        d0, d1, d2_, _ = accel(q0 + h * kc[0], q1 + h * kc[1], q2 + h * kc[2],
                               w1 + h * c0, v2 + h * c1_, w3 + h * c2, u0, u1, u2, k)
        kd_ = (w1 + h * c0, v2 + h * c1_, w3 + h * c2)
        q0 += h / 6.0 * (w1 + 2.0 * kb[0] + 2.0 * kc[0] + kd_[0])
        q1 += h / 6.0 * (v2 + 2.0 * kb[1] + 2.0 * kc[1] + kd_[1])
        q2 += h / 6.0 * (w3 + 2.0 * kb[2] + 2.0 * kc[2] + kd_[2])
        w1 += h / 6.0 * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
        v2 += h / 6.0 * (a1 + 2.0 * b1 + 2.0 * c1_ + d1)
        w3 += h / 6.0 * (a2 + 2.0 * b2 + 2.0 * c2 + d2_)
        n += 1

    out[:] = nan
    out[14] = 1.0 if diverged else 0.0
    if diverged:
        return
    out[0] = contact_time
    out[1] = engage_time
    if not math.isnan(contact_time) and not math.isnan(rise_at):
        out[2] = rise_at - contact_time
    out[3] = peak
    out[4] = (peak - F_D) / F_D * 100.0
    if not math.isnan(contact_time) and in_band:
        out[5] = band_entry - contact_time
    cnt = max(ss_n, 1)
    out[6] = ss_sum / cnt
    out[7] = math.sqrt(ss_sq / cnt)
    out[8] = ss_max
    out[9] = jm0 * 180.0 / math.pi
    out[10] = jm1 * 1e3
    out[11] = jm2 * 180.0 / math.pi
    if j3_in:
        out[12] = j3_entry
    out[13] = losses


def grid_reference():
    n_grid = int(round(DURATION / T_C)) * SUBSTEPS + 1
    return reference(n_grid, T_C / SUBSTEPS)


def study(runs, seed):
    """The peer's 2000-run study: k ~ U[6000, 60000], sigma_k = 500 N/m,
    each run its own seed. Returns (metrics, seconds of the runs)."""
    ref = grid_reference()
    out = np.empty((runs, len(METRICS)))
    simulate(56769.7894, 500.0, 0, ref, out[0])  # compile (or load the cache) before timing
    rng = np.random.default_rng(seed)
    ks = rng.uniform(6000.0, 60000.0, runs)
    t0 = time.perf_counter()
    for i in range(runs):
        simulate(ks[i], 500.0, seed * 1_000_003 + i, ref, out[i])
    return out, time.perf_counter() - t0


def check(binary, cases):
    """Each case's metrics from the peer against `forcesweep simulate`."""
    ref = grid_reference()
    worst = 0.0
    out = np.empty(len(METRICS))
    for k in cases:
        simulate(k, 0.0, 0, ref, out)
        text = subprocess.run(
            [binary, "simulate", "--wall-stiffness", repr(k)], check=True, capture_output=True, text=True
        ).stdout
        theirs = {}
        for line in text.splitlines():
            name, value = line.split()[:2]
            theirs[name] = value
        for i, name in enumerate(METRICS):
            value = theirs[name]
            if name == "diverged":
                assert (value == "true") == (out[i] == 1.0), (k, name)
                continue
            mine = out[i]
            if value in ("none", "null"):
                assert math.isnan(mine), (k, name, mine, value)
                continue
            v = float(value)
            floor = 1e-9 if name != "joint3_settle_time" else 1e-6
            rel = abs(mine - v) / max(abs(v), floor)
            worst = max(worst, rel if abs(mine - v) > 1e-12 else 0.0)
            assert rel < 1e-6, f"k = {k}: {name} peer {mine!r}, forcesweep {v!r}"
        print(f"k = {k:>10}: every metric within 1e-6 relative")
    print(f"largest relative difference: {worst:.2e}")


def compare(binary, rounds, runs):
    """Alternates the peer's study with `forcesweep run benches/speed.toml
    --threads 1` on each SIMD path the CPU has; prints the medians."""
    import os
    import statistics
    import tempfile

    speed = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "speed.toml")
    paths = []
    for path in ["avx512", "avx2", "portable"]:
        probe = subprocess.run([binary, "simulate", "--duration", "0.01", "--ss-window", "0.005", "--joint-error-skip", "0"], env={**os.environ, "FORCESWEEP_SIMD": path},
                               capture_output=True)
        if probe.returncode == 0:
            paths.append(path)
    rates = {p: [] for p in ["peer"] + paths}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):
            _, secs = study(runs, 11)
            rates["peer"].append(runs / secs)
            for path in paths:
                t0 = time.perf_counter()
                subprocess.run([binary, "run", speed, "--threads", "1", "--no-report", "--quiet", "--force",
                                "--out", os.path.join(tmp, path)],
                               env={**os.environ, "FORCESWEEP_SIMD": path}, check=True)
                rates[path].append(2000 / (time.perf_counter() - t0))
            print(f"round {r + 1}: " + ", ".join(f"{k} {v[-1]:.0f}" for k, v in rates.items()) + " runs/s",
                  flush=True)
    peer = statistics.median(rates["peer"])
    print(f"\n| what | runs/s (median of {rounds}) | against the peer |")
    print("|---|---|---|")
    print(f"| numba peer ({runs} runs, in-process, after compilation) | {peer:.0f} | 1 |")
    for path in paths:
        m = statistics.median(rates[path])
        print(f"| `forcesweep run benches/speed.toml --threads 1`, `{path}` (2000 runs, end to end) | {m:.0f} | {m / peer:.1f}x |")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("study", help="time a study of the speed scenario")
    s.add_argument("--runs", type=int, default=2000)
    s.add_argument("--seed", type=int, default=11)
    s.add_argument("--out", help="save the metrics (runs x 15) to this .npy file")
    c = sub.add_parser("check", help="compare metrics with forcesweep simulate")
    c.add_argument("--forcesweep", required=True, help="path of the forcesweep binary")
    m = sub.add_parser("compare", help="time the peer against forcesweep on each SIMD path, alternated")
    m.add_argument("--forcesweep", required=True, help="path of the forcesweep binary")
    m.add_argument("--rounds", type=int, default=5)
    m.add_argument("--runs", type=int, default=1000, help="runs of each peer study")
    a = p.parse_args()
    if a.cmd == "study":
        out, secs = study(a.runs, a.seed)
        if a.out:
            np.save(a.out, out)
        ss = out[:, 8]
        print(f"peer: {a.runs} runs in {secs:.3f} s, {a.runs / secs:.1f} runs/s "
              f"(ss_error_max_abs <= 0.5 N in {np.mean(ss <= 0.5) * 100:.1f} % of runs, diverged {int(out[:, 14].sum())})")
    elif a.cmd == "compare":
        compare(a.forcesweep, a.rounds, a.runs)
    else:
        check(a.forcesweep, [6000.0, 9000.0, 20000.0, 35000.0, 56769.7894, 60000.0])


if __name__ == "__main__":
    sys.exit(main())
