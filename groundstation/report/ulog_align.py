"""The vehicles' own PX4 logs (ULogs) as the energy report's battery source, tied to the MCAP.

A ULog's timestamps are the flight controller's boot time (µs), the MCAP's are UTC (ns).
Neither PX4 SITL nor a motion-capture fleet gives the ULog a UTC reference (SITL's GPS is the
simulator's clock; `time_ref_utc` is 0), so each ULog is aligned to its vehicle's battery
telemetry in the MCAP, which is the same quantity sampled by the same battery monitor:

1. **Coarse**: both currents on a 20 ms grid; for every clock scale in :data:`SCALES`
   (UTC seconds per boot second: 1 for a flight controller's crystal, up to 2.5 for a
   lockstep simulator at a real-time factor of 0.4) the ULog's current is stretched onto the
   grid and Pearson's correlation taken over the overlap at every lag where the two overlap
   by half the shorter series (and at least :data:`MIN_OVERLAP_S`); the best scale is
   refined, and its peak gives a linear map boot → UTC. The take-off and landing steps of
   the current make the peak unique; below :data:`MIN_CORRELATION` the ULog is refused.
2. **Same samples**: a telemetry sample is one of the ULog's own where voltage and current
   agree on MAVLink's grid (1 mV, 10 mA) and a single ULog sample within
   :data:`MATCH_WINDOW_S` of the coarse map does; the pairs in order on both clocks are
   anchors, each offset the median of its :data:`MATCH_SMOOTH` neighbours (the radio's
   latency jitters). They count where :data:`MIN_PAIRED_SHARE` of the telemetry's distinct
   samples pair: the ULog then logged what the telemetry carried (every sample, as
   `firmware_params/logger_topics.txt` has PX4 log them).
3. **Current windows**, where the samples do not pair (a ULog logging at another rate):
   windows of :data:`WINDOW_S` (every :data:`HOP_S`) shifted by ±:data:`SEARCH_S` around
   the map in 2 ms steps to the least mean squared difference with the telemetry's
   current (parabolic peak), twice, the second time on the first pass's clock rate. A
   window counts where its current varies (std ≥ :data:`MIN_WINDOW_STD_A`) and its minimum
   is sharp. Without such windows, the coarse map alone.

The map is piecewise linear through the anchors and beyond them on their mean clock rate.
The telemetry's samples arrive over the radio a few to tens of ms after PX4 stamped them;
pairing puts each ULog sample at its copy's arrival, so both reports carry the same latency.
Needs the MCAP to hold some battery telemetry of each vehicle (10 s of flight is plenty);
where the radio dropped the rest, the ULog fills it in.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.signal import correlate, correlation_lags

from groundstation.flightlog.reader import BatterySeries
from groundstation.flightlog.ulog import UlogBattery

GRID_S = 0.02
MIN_OVERLAP_S = 10.0
WINDOW_S = 8.0
HOP_S = 4.0
SEARCH_S = 0.3
STEP_S = 0.002
MIN_WINDOW_STD_A = 0.2
MIN_CORRELATION = 0.8
MATCH_WINDOW_S = 5.0
MIN_MATCHES = 20
MATCH_SMOOTH = 9
# Measured: 0.73–0.85 of the distinct telemetry samples paired in three PX4 SITL flights
# (ULog logging every sample); 0.17–0.40 paired by coincidence with a ULog of other instants.
MIN_PAIRED_SHARE = 0.6
# Clock scales searched (UTC seconds per boot second): a flight controller's crystal is 1 to
# a few ppm; a lockstep simulator below real time runs PX4's clock slow (real-time factor
# 0.4 → 2.5 UTC s per boot s).
SCALES = tuple(float(x) for x in np.arange(0.95, 2.5001, 0.005))


class AlignmentError(ValueError):
    """A ULog cannot be tied to the flight's clock; the message names the file and why."""


@dataclass(frozen=True)
class Alignment:
    """How one ULog's boot time maps to the MCAP's UTC."""

    anchors_boot_us: np.ndarray  # (K,) window centres, boot µs (K may be 0)
    anchors_offset_ns: np.ndarray  # (K,) UTC ns − boot ns there
    coarse_offset_ns: int
    correlation: float  # the coarse peak's normalised cross-correlation
    residual_a: float  # rms current difference, ULog vs telemetry, after alignment
    method: str = "coarse"  # "same samples", "current windows" or "coarse" (see above)

    @property
    def rate_ppm(self) -> float:
        """How much faster UTC runs than the boot clock, from the anchors (ppm; 0 with fewer
        than two): a lockstep simulator at real-time factor 0.95 gives about +52 600."""
        if self.anchors_boot_us.size < 2:
            return 0.0
        t = (self.anchors_boot_us - self.anchors_boot_us[0]) / 1e6
        slope = np.polyfit(t, (self.anchors_offset_ns - self.coarse_offset_ns) / 1e9, 1)[0]
        return float(slope * 1e6)

    def to_utc_ns(self, boot_us: np.ndarray) -> np.ndarray:
        """UTC ns of boot times: piecewise linear through the anchors, and beyond them on
        the anchors' mean clock rate."""
        boot_us = np.asarray(boot_us, dtype=np.int64)
        boot_ns = boot_us * 1000
        if self.anchors_boot_us.size == 0:
            return boot_ns + self.coarse_offset_ns
        at = self.anchors_boot_us.astype(float)
        rel_off = (self.anchors_offset_ns - self.coarse_offset_ns).astype(float)
        t = boot_us.astype(float)
        rel = np.interp(t, at, rel_off)
        slope = self.rate_ppm * 1e-6 * 1e3  # ns of offset per µs of boot time
        rel = np.where(t < at[0], rel_off[0] + slope * (t - at[0]), rel)
        rel = np.where(t > at[-1], rel_off[-1] + slope * (t - at[-1]), rel)
        return boot_ns + self.coarse_offset_ns + np.round(rel).astype(np.int64)

    @property
    def utc_per_boot_s(self) -> float:
        """UTC seconds per second of the boot clock (1 for a real flight controller; a
        lockstep simulator at real-time factor r: 1/r)."""
        return 1.0 + self.rate_ppm * 1e-6

    @property
    def drift_ms(self) -> float:
        """How far the offset moved over the anchors (0 for one clock rate)."""
        if self.anchors_offset_ns.size < 2:
            return 0.0
        return float(np.ptp(self.anchors_offset_ns) / 1e6)


def _on_grid(t_s: np.ndarray, y: np.ndarray, dt: float) -> np.ndarray:
    grid = np.arange(0.0, t_s[-1] - t_s[0] + dt / 2, dt)
    return np.interp(grid, t_s - t_s[0], y)


def _best_lag(m: np.ndarray, u: np.ndarray) -> tuple[int, float]:
    """(lag, Pearson r) of the best match m[n] ~ u[n − lag] over the lags where the two
    overlap by half the shorter (and at least MIN_OVERLAP_S, where both are longer)."""
    m, u = m - m.mean(), u - u.mean()  # (Pearson's r below is shift-free; this keeps it exact)
    lags = correlation_lags(m.size, u.size, mode="full")
    smu = correlate(m, u, mode="full", method="fft")

    def sums(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c1 = np.concatenate([[0.0], np.cumsum(x)])
        c2 = np.concatenate([[0.0], np.cumsum(x * x)])
        return c1[hi] - c1[lo], c2[hi] - c2[lo]

    lo = np.maximum(0, lags)
    hi = np.minimum(m.size, u.size + lags)
    n = (hi - lo).astype(float)
    shorter = min(m.size, u.size) * GRID_S
    ok = n * GRID_S >= max(min(MIN_OVERLAP_S, 0.9 * shorter), 0.5 * shorter)
    lo, hi = np.where(ok, lo, 0), np.where(ok, hi, 1)
    sm, smm = sums(m, lo, hi)
    su, suu = sums(u, lo - np.where(ok, lags, 0), hi - np.where(ok, lags, 0))
    n = np.where(ok, n, 1.0)
    cov = smu - sm * su / n
    var = (smm - sm * sm / n) * (suu - su * su / n)
    ncc = np.where(ok & (var > 0), cov / np.sqrt(np.where(var > 0, var, 1.0)), -np.inf)
    k = int(np.argmax(ncc))
    return int(lags[k]), float(ncc[k])


def coarse_map(
    mcap_utc_ns: np.ndarray, mcap_a: np.ndarray, boot_us: np.ndarray, ulog_a: np.ndarray
) -> tuple[int, float, float]:
    """(UTC ns at the ULog's first sample, UTC seconds per boot second, Pearson r): the
    best of one lag per clock scale in :data:`SCALES` (then refined around it), from the
    whole currents."""
    m = _on_grid((mcap_utc_ns - mcap_utc_ns[0]) / 1e9, mcap_a, GRID_S)
    u_t = (boot_us - boot_us[0]) / 1e6

    def at(scale: float) -> tuple[int, float]:
        # the ULog's current on the MCAP's grid, its clock stretched by `scale`
        grid = np.arange(0.0, u_t[-1] * scale + GRID_S / 2, GRID_S) / scale
        return _best_lag(m, np.interp(grid, u_t, ulog_a))

    def step(span: float) -> float:  # a scale step that moves the ends by under a grid step
        return max(GRID_S / max(span, 1.0), 1e-5)

    results = {sc: at(sc) for sc in SCALES}
    best = max(results, key=lambda sc: results[sc][1])
    fine = step(u_t[-1] * best)
    for sc in np.arange(best - 0.01, best + 0.01 + fine / 2, max(fine, 2e-4)):
        results[float(sc)] = at(float(sc))
    best = max(results, key=lambda sc: results[sc][1])
    lag, r = results[best]
    first_utc = int(mcap_utc_ns[0]) + round(lag * GRID_S * 1e9)
    return first_utc, float(best), r


def _fine_anchor(
    t_us: np.ndarray,
    a: np.ndarray,
    mcap_utc_ns: np.ndarray,
    mcap_a: np.ndarray,
    offset_ns: float,
    slope: float,
    centre_us: float,
) -> float | None:
    """The offset (ns) at `centre_us` at which this window's current, on a clock of `slope`
    (offset change per boot time), best matches the telemetry's; None where it is unsure."""
    shifts = np.arange(-SEARCH_S, SEARCH_S + STEP_S / 2, STEP_S)
    base = (t_us * 1000 + offset_ns + slope * (t_us - centre_us) * 1000 - mcap_utc_ns[0]) / 1e9
    mt = (mcap_utc_ns - mcap_utc_ns[0]) / 1e9
    if base[0] + shifts[0] < mt[0] or base[-1] + shifts[-1] > mt[-1]:
        return None  # the telemetry does not cover the window at every shift
    cost = np.array([np.mean((np.interp(base + s, mt, mcap_a) - a) ** 2) for s in shifts])
    k = int(np.argmin(cost))
    if k in (0, shifts.size - 1) or cost[k] > 0.25 * np.median(cost):
        return None  # at the search's edge, or no sharp minimum
    c0, c1, c2 = cost[k - 1 : k + 2]
    denom = c0 - 2 * c1 + c2
    frac = 0.5 * (c0 - c2) / denom if denom > 0 else 0.0
    return offset_ns + (shifts[k] + frac * STEP_S) * 1e9


def _anchors(
    t: np.ndarray,
    a: np.ndarray,
    mt: np.ndarray,
    ma: np.ndarray,
    offset: int,
    prior: Alignment | None,
) -> tuple[np.ndarray, np.ndarray]:
    """(boot µs, offset ns) of each window that matched (see the module docstring); with
    `prior`, each window is searched around the prior's offset there, on its clock rate."""
    slope = prior.rate_ppm * 1e-6 if prior is not None else 0.0
    anchors_t, anchors_off = [], []
    start = t[0]
    while start + WINDOW_S * 1e6 <= t[-1]:
        sel = (t >= start) & (t < start + WINDOW_S * 1e6)
        if sel.sum() >= 10 and np.std(a[sel]) >= MIN_WINDOW_STD_A:
            centre = float(np.mean(t[sel]))
            guess = (
                offset
                if prior is None
                else float(prior.to_utc_ns(np.array([round(centre)]))[0] - round(centre) * 1000)
            )
            fine = _fine_anchor(t[sel], a[sel], mt, ma, guess, slope, centre)
            if fine is not None:
                anchors_t.append(centre)
                anchors_off.append(fine)
        start += HOP_S * 1e6
    t_arr, off_arr = np.array(anchors_t), np.array(anchors_off)
    if off_arr.size >= 3:  # drop a window that disagrees with the others' line
        fit = np.polyval(np.polyfit(t_arr - t_arr[0], off_arr, 1), t_arr - t_arr[0])
        dev = np.abs(off_arr - fit)
        keep = dev < max(0.02e9, 5 * np.median(dev))
        t_arr, off_arr = t_arr[keep], off_arr[keep]
    return np.round(t_arr).astype(np.int64), np.round(off_arr).astype(np.int64)


def _exact_anchors(
    ulog: UlogBattery, mt: np.ndarray, mv: np.ndarray, ma: np.ndarray, prior: Alignment
) -> tuple[np.ndarray, np.ndarray]:
    """(boot µs, offset ns) of the telemetry samples that are one of the ULog's own: the same
    voltage and current to MAVLink's resolution (1 mV, 10 mA), a single such sample within
    :data:`MATCH_WINDOW_S` of where `prior` puts it, in the order of both clocks; each
    offset the median of its :data:`MATCH_SMOOTH` neighbours (the radio's latency jitters).
    None (empty) unless :data:`MIN_PAIRED_SHARE` of the telemetry's samples pair."""
    t = ulog.boot_us
    utc_prior = prior.to_utc_ns(t)
    if np.any(np.diff(utc_prior) <= 0):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    guess = np.interp(mt.astype(float), utc_prior.astype(float), t.astype(float))
    span = max(MATCH_WINDOW_S, 0.1 * (t[-1] - t[0]) / 1e6) * 1e6
    lo = np.searchsorted(t, guess - span)
    hi = np.searchsorted(t, guess + span)
    # both on MAVLink's grid (mV, cA): PX4 sends its own float values rounded to it
    uv, ua = np.round(ulog.voltage_v * 1000), np.round(ulog.current_a * 100)
    tv, ta = np.round(mv * 1000), np.round(ma * 100)
    pairs, candidates = [], 0
    t_lo = np.searchsorted(mt, mt - MATCH_WINDOW_S * 1e9)
    t_hi = np.searchsorted(mt, mt + MATCH_WINDOW_S * 1e9)
    for j in range(mt.size):
        if not (np.isfinite(mv[j]) and np.isfinite(ma[j])) or hi[j] <= lo[j]:
            continue
        near = slice(t_lo[j], t_hi[j])
        if np.count_nonzero((tv[near] == tv[j]) & (ta[near] == ta[j])) > 1:
            continue  # the telemetry itself repeats it (idle on the ground): no clue
        candidates += 1
        seg = slice(lo[j], hi[j])
        same = np.flatnonzero((uv[seg] == tv[j]) & (ua[seg] == ta[j]))
        if same.size == 1:
            pairs.append((lo[j] + int(same[0]), j))
    # A ULog that logged the telemetry's samples pairs nearly every distinct one; one that
    # logged others (another rate) pairs only coincidences, which are no clock.
    if len(pairs) < max(MIN_MATCHES, MIN_PAIRED_SHARE * candidates):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    iu = np.array([p[0] for p in pairs])
    jm = np.array([p[1] for p in pairs])
    keep = _increasing(iu)  # j increases already; keep the longest chain where i does too
    iu, jm = iu[keep], jm[keep]
    if iu.size < MIN_MATCHES:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    off = mt[jm].astype(np.int64) - t[iu] * 1000
    half = MATCH_SMOOTH // 2
    padded = np.pad(off.astype(float), half, mode="edge")
    smooth = np.median(np.lib.stride_tricks.sliding_window_view(padded, MATCH_SMOOTH), axis=1)
    good = np.abs(off - smooth) < 0.05e9  # a wrong match is far off its neighbours
    return t[iu][good], np.round(smooth[good]).astype(np.int64)


def _increasing(x: np.ndarray) -> np.ndarray:
    """Mask of a longest strictly increasing subsequence of `x` (patience sorting)."""
    tails: list[int] = []  # index in x of the smallest tail of each length
    prev = np.full(x.size, -1)
    for k, v in enumerate(x):
        pos = int(np.searchsorted([x[i] for i in tails], v, side="left"))
        if pos > 0:
            prev[k] = tails[pos - 1]
        if pos == len(tails):
            tails.append(k)
        else:
            tails[pos] = k
    mask = np.zeros(x.size, dtype=bool)
    k = tails[-1] if tails else -1
    while k >= 0:
        mask[k] = True
        k = prev[k]
    return mask


def align(ulog: UlogBattery, telemetry: BatterySeries | None, label: str) -> Alignment:
    """Tie `ulog` to the MCAP's clock through `telemetry` (its vehicle's battery samples);
    AlignmentError names the file and the vehicle `label` if it cannot."""
    where = f"{ulog.path}"
    if telemetry is None or telemetry.utc_ns.size < 20:
        n = 0 if telemetry is None else telemetry.utc_ns.size
        raise AlignmentError(
            f"{where}: cannot align to the flight log: it holds {n} battery samples of "
            f"{label} (the ULog is tied to the log's clock by its battery current; "
            "at least 20 are needed)"
        )
    if np.all(ulog.current_a < 0):
        raise AlignmentError(
            f"{where}: battery_status.current_a is negative throughout "
            f"({ulog.current_a.min():g} to {ulog.current_a.max():g} A): PX4's 'no current "
            f"sensor' (SIH reports -1 A), so {label}'s power was not measured and there is "
            "nothing to align on"
        )
    ok = np.isfinite(telemetry.current_a)
    mt, ma = telemetry.utc_ns[ok], telemetry.current_a[ok]
    if ma.size < 20 or np.std(ma) < MIN_WINDOW_STD_A or np.std(ulog.current_a) < MIN_WINDOW_STD_A:
        raise AlignmentError(
            f"{where}: cannot align to the flight log: battery current_a of {label} "
            f"hardly varies (std {np.std(ma):.3g} A in the log, {np.std(ulog.current_a):.3g} A "
            "in the ULog): nothing to align on (was the vehicle flown?)"
        )
    first_utc, scale, corr = coarse_map(mt, ma, ulog.boot_us, ulog.current_a)
    if corr < MIN_CORRELATION:
        raise AlignmentError(
            f"{where}: its battery current_a does not match {label}'s in the flight "
            f"log (best normalised cross-correlation {corr:.2f} < {MIN_CORRELATION}): "
            "a ULog of another flight or vehicle?"
        )
    t0, t1 = int(ulog.boot_us[0]), int(ulog.boot_us[-1])
    offset = first_utc - t0 * 1000
    coarse = Alignment(  # the coarse map as two anchors: the ULog's first and last samples
        np.array([t0, t1], np.int64),
        np.array([offset, offset + round((scale - 1.0) * (t1 - t0) * 1000)], np.int64),
        offset,
        corr,
        float("nan"),
    )
    anchors_t_arr, anchors_off_arr = coarse.anchors_boot_us, coarse.anchors_offset_ns
    prior = coarse
    exact = _exact_anchors(ulog, mt, telemetry.voltage_v[ok], ma, coarse)
    if exact[0].size >= MIN_MATCHES:
        alignment = Alignment(*exact, offset, corr, float("nan"), "same samples")
        return _with_residual(alignment, ulog, mt, ma)
    for _ in range(2):  # windows around the coarse map, then around the first windows' map
        found = _anchors(ulog.boot_us, ulog.current_a, mt, ma, offset, prior)
        if found[0].size < 2:
            break
        anchors_t_arr, anchors_off_arr = found
        prior = Alignment(*found, offset, corr, float("nan"))
    method = "current windows" if anchors_t_arr is not coarse.anchors_boot_us else "coarse"
    alignment = Alignment(anchors_t_arr, anchors_off_arr, offset, corr, float("nan"), method)
    return _with_residual(alignment, ulog, mt, ma)


def _with_residual(
    alignment: Alignment, ulog: UlogBattery, mt: np.ndarray, ma: np.ndarray
) -> Alignment:
    """`alignment` with the rms difference of the ULog's current from the telemetry's."""
    t, a = ulog.boot_us, ulog.current_a
    utc = alignment.to_utc_ns(t)
    inside = (utc >= mt[0]) & (utc <= mt[-1])
    resid = a[inside] - np.interp((utc[inside] - mt[0]) / 1e9, (mt - mt[0]) / 1e9, ma)
    rms = float(np.sqrt(np.mean(resid**2))) if resid.size else float("nan")
    return replace(alignment, residual_a=rms)


def aligned_series(ulog: UlogBattery, alignment: Alignment) -> BatterySeries:
    """The ULog's battery samples on the MCAP's clock, as the report reads batteries."""
    utc = alignment.to_utc_ns(ulog.boot_us)
    order = np.argsort(utc, kind="stable")
    return BatterySeries(
        utc_ns=utc[order],
        voltage_v=ulog.voltage_v[order],
        current_a=ulog.current_a[order],
        remaining=np.full(utc.size, np.nan),
    )
