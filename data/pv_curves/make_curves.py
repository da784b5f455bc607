"""Make the reference pressure-volume laws shipped with metacap-sim.

Run ``python data/pv_curves/make_curves.py`` (add ``--fit`` to redo the metacap_fig1
calibration from its starting guess and print the new parameters). The CSV files are written
next to this script. The output is deterministic: every law is a closed-form function sampled on
a fixed grid.

None of these laws is finite-element output. The source paper (Jin, Yang et al., Adv. Intell.
Syst. 2023, "snapping metacaps") gives no tabulated P-V data, so each law is a smooth analytic
function built to have the shape the paper describes; metacap_fig1 is additionally calibrated so
the paper's Boyle snap model gives back the paper's four energies (V0 = 10 and 90 mL).

A law is P(dV): gauge pressure against the volume change of the cap (or actuator) from its
undeformed state, dV >= 0, P(0) = 0. Inside this script, dimensional laws use dV in mL and P in
kPa (so an integral of P dV is in mJ); the thin/thick caps use dV/R^3 and P/mu.

After writing, every table is read back, interpolated the way the package does it
(``scipy.interpolate.CubicSpline(dv_m3, p_pa)``, not-a-knot) and checked: spline error against
the formula, the features (peaks, valleys, zeros, class) and, for metacap_fig1, the snap
energies at P0 = 101300 Pa (the paper) and 101325 Pa (the package default).
"""

import sys
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq, least_squares
from scipy.special import expit

HERE = Path(__file__).resolve().parent
GENERATED_BY = "data/pv_curves/make_curves.py"
MU = 0.36e6          # Pa, Elite Double 32 (paper)
RADIUS = 30e-3       # m, cap radius (paper)
R3_ML = RADIUS**3 * 1e6   # R^3 in mL (27 mL)
ML, KPA = 1e-6, 1e3       # mL -> m^3, kPa -> Pa


# --------------------------------------------------------------------------- laws

def metacap(x, a, b, xc, w, gv, xv, d, m1, m2, xe, le):
    """Bistable metacap law P(x) [kPa], x = dV [mL].

    P = (1 - T) F + T G, a smooth hand-over from a pre-snap branch F to an everted branch G:

    - F(x) = a x / (1 + x/b): softening pre-snap branch (initial stiffness a [kPa/mL]).
    - T(x) = (s((x - xc)/w) - s(-xc/w)) / (1 - s(-xc/w)), s the logistic function: a step
      of width w [mL] at xc [mL], with T(0) = 0 exactly so that P(0) = 0. It makes the single
      peak and the sharp drop.
    - G(x) = gv + (m2 - m1)/2 (sqrt(u^2 + d^2) - d) + (m1 + m2)/2 u + 1 kPa exp((x - xe)/le),
      u = x - xv: a convex everted branch, a rounded corner (radius d [mL]) between the
      descending slope m1 < 0 and the rising slope m2 > 0 [kPa/mL] (the single negative
      valley, then the single upward zero), plus an exponential stiffening term.
    """
    t0 = expit(-xc / w)
    T = (expit((x - xc) / w) - t0) / (1.0 - t0)
    F = a * x / (1.0 + x / b)
    u = x - xv
    G = (gv + 0.5 * (m2 - m1) * (np.sqrt(u * u + d * d) - d) + 0.5 * (m1 + m2) * u
         + np.exp((x - xe) / le))
    return (1.0 - T) * F + T * G


# Calibrated metacap_fig1 parameters (units: kPa, mL). Free in the fit: a, xc, gv, xv, m1, m2;
# fixed by hand: b, w, d, xe, le. Targets: the four paper energies plus peak at (5 mL, 40 kPa).
METACAP_FIG1 = dict(a=13.319493755653337, b=8.0, xc=5.695034085419737, w=0.2,
                    gv=-13.920999052388115, xv=11.70258403459862, d=1.0,
                    m1=-4.233487598435801, m2=9.182606639692114, xe=20.0, le=1.5)
METACAP_START = dict(a=13.28, b=8.0, xc=5.745, w=0.2, gv=-8.5, xv=12.43, d=1.0,
                     m1=-1.5, m2=8.96, xe=20.0, le=1.5)
METACAP_FREE = ("a", "xc", "gv", "xv", "m1", "m2")


def cubic_snap(x, xp, xv, p_peak):
    """Cubic snap law with P(0) = 0, a peak at xp and a valley at xv > xp.

    P(x) = alpha (x^3 - 1.5 (xp + xv) x^2 + 3 xp xv x), so P'(x) = 3 alpha (x - xp)(x - xv),
    alpha set by P(xp) = p_peak. With r = xv/xp the valley is P(xv) = p_peak r^2 (1.5 - 0.5 r)
    / (1.5 r - 0.5): positive (monostable) for r < 3, negative (bistable) for r > 3.
    Units follow the arguments (mL and kPa, or dV/R^3 and P/mu).
    """
    shape = lambda y: y**3 - 1.5 * (xp + xv) * y**2 + 3.0 * xp * xv * y
    return p_peak * shape(x) / shape(xp)


def thick_cap(x, c1=2.5, x0=0.1, c3=0.3):
    """Monotone thick-cap law, normalised: P/mu = c1 x / (1 + x/x0) + c3 x^3, x = dV/R^3.

    P' = c1 / (1 + x/x0)^2 + 3 c3 x^2 > 0 everywhere: concave at first, stiffening later.
    """
    return c1 * x / (1.0 + x / x0) + c3 * x**3


def bending_actuator(y, A=30.0, y0=10.0, k=0.7):
    """Monotone, softening bending-actuator law P(y) [kPa], y = dV [mL].

    P = A (1 - exp(-y/y0)) + k y: initial stiffness A/y0 + k [kPa/mL], tending to the slope
    k; P' > 0 and P'' < 0 everywhere.
    """
    return A * (1.0 - np.exp(-y / y0)) + k * y


# ----------------------------------------------------------------------- sampling, files

def grid(f, x_end, n):
    """n points on [0, x_end], equally spaced in arc length of the scaled curve
    (x/x_end, P/P_range) mixed with plain x, so steep parts get more rows."""
    xs = np.linspace(0.0, x_end, 40001)
    ps = f(xs)
    slope = np.gradient(ps, xs) * x_end / (ps.max() - ps.min())
    ds = 1.0 + np.sqrt(1.0 + slope**2)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (ds[1:] + ds[:-1]) * np.diff(xs))])
    x = np.interp(np.linspace(0.0, s[-1], n), s, xs)
    x[0], x[-1] = 0.0, x_end
    return x


def write_csv(name, meta, header, x, p):
    """Write a comment-headed table; values in repr (round-trip) precision."""
    lines = [f"# name: {name}"] + [f"# {k}: {v}" for k, v in meta.items()]
    lines += [f"# generated_by: {GENERATED_BY}", header]
    lines += [f"{float(a)!r},{float(b)!r}" for a, b in zip(x, p)]
    path = HERE / f"{name}.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def read_csv(path):
    """Read a table back the way the package loader does: (metadata, header, dV, P) raw."""
    meta, header, rows = {}, None, []
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            key, _, value = line[1:].partition(":")
            meta[key.strip()] = value.strip()
        elif header is None:
            header = line.split(",")
        elif line.strip():
            rows.append([float(v) for v in line.split(",")])
    rows = np.array(rows)
    return meta, header, rows[:, 0], rows[:, 1]


def spline_si(path):
    """CubicSpline(dv_m3, p_pa) of a written table, scaling normalised tables by mu, R."""
    meta, header, x, p = read_csv(path)
    if header[0] == "dV_over_R3":
        sv, sp = RADIUS**3, MU
    else:
        sv, sp = ML, KPA
    return CubicSpline(x * sv, p * sp), x * sv, p * sp


# ------------------------------------------------------------------------ snap model

def features(sp, v_end):
    """Interior maxima, minima and zeros of a spline on (0, v_end]."""
    dp = sp.derivative()
    crit = [r for r in dp.roots(extrapolate=False) if 0.0 < r < v_end]
    peaks = [r for r in crit if dp.derivative()(r) < 0]
    valleys = [r for r in crit if dp.derivative()(r) > 0]
    zeros = [r for r in sp.roots(extrapolate=False) if 1e-12 < r <= v_end]
    return peaks, valleys, zeros


def law_class(sp, v_end):
    peaks, valleys, zeros = features(sp, v_end)
    if not peaks:
        return "monotone"
    return "bistable" if any(z > peaks[0] for z in zeros) else "monostable"


def snap(sp, v_end, V0, P0=101300.0):
    """Quasi-static isothermal snap from the first peak (DESIGN.md section 1). SI in, SI out.

    Returns onset (vs, Ps), landing (vt, Pt), dE_air, dE_cap [J] and the stability onset.
    """
    E = sp.antiderivative()
    vs = features(sp, v_end)[0][0]
    Ps = float(sp(vs))
    pV = (P0 + Ps) * (V0 + vs)
    h = lambda v: pV / (V0 + v) - P0 - sp(v)          # driving pressure P_gas - P
    g = np.linspace(vs * (1 + 1e-7), v_end, 200001)
    hv = h(g)
    i = np.nonzero((hv[:-1] > 0) & (hv[1:] <= 0))[0]
    if not len(i):
        raise RuntimeError(f"V0 = {V0 / ML:g} mL: no landing inside the table")
    vt = brentq(h, g[i[0]], g[i[0] + 1], xtol=1e-18, rtol=1e-14)
    dE_air = pV * np.log((V0 + vt) / (V0 + vs)) - P0 * (vt - vs)
    dE_cap = float(E(vs) - E(vt))
    # stability onset: first v with P'(v) (V0 + v) + (P0 + P(v)) < 0
    q = lambda v: sp.derivative()(v) * (V0 + v) + P0 + sp(v)
    gg = np.linspace(0.0, v_end, 200001)
    qv = q(gg)
    j = np.nonzero(qv < 0)[0]
    v_stab = brentq(q, gg[j[0] - 1], gg[j[0]], xtol=1e-18) if len(j) else None
    return dict(vs=vs, Ps=Ps, vt=vt, Pt=float(sp(vt)), dE_air=dE_air, dE_cap=dE_cap,
                v_stab=v_stab)


TARGETS = ((10.0, 97.6e-3, 19.3e-3), (90.0, 370.2e-3, -10.3e-3))   # V0 [mL], dE_air, dE_cap [J]


def fit_metacap():
    """Least squares on the relative errors of the four energies and of the peak (5 mL, 40 kPa),
    on a dense spline of the law (the written table is checked afterwards)."""
    x = np.linspace(0.0, 22.0, 6001)

    def residuals(q):
        prm = dict(METACAP_START, **dict(zip(METACAP_FREE, q)))
        sp = CubicSpline(x * ML, metacap(x, **prm) * KPA)
        out = []
        for V0, ea, ec in TARGETS:
            try:
                r = snap(sp, x[-1] * ML, V0 * ML)
            except (RuntimeError, IndexError):
                return np.full(6, 10.0)
            out += [r["dE_air"] / ea - 1, r["dE_cap"] / ec - 1]
        return out + [r["vs"] / (5 * ML) - 1, r["Ps"] / (40 * KPA) - 1]

    sol = least_squares(residuals, [METACAP_START[k] for k in METACAP_FREE], diff_step=1e-5,
                        x_scale=[1, 0.1, 1, 0.1, 0.3, 1])
    prm = dict(METACAP_START, **dict(zip(METACAP_FREE, sol.x)))
    print("fitted metacap_fig1 parameters (paste into METACAP_FIG1):")
    print("  " + ", ".join(f"{k}={float(v)!r}" for k, v in prm.items()))
    print("  residuals:", np.array(sol.fun))
    return prm


# ------------------------------------------------------------------------------ laws table

def build(prm):
    """(name, law f, x_end, n rows, header, metadata) of every shipped law."""
    meta_prm = ", ".join(f"{k}={v:.6g}" for k, v in prm.items())
    f_meta = lambda x: metacap(x, **prm)
    peak_meta = 40.0
    # metacap_fig1 table ends where the stiffening tail reaches 2x the peak pressure
    x_meta = brentq(lambda x: f_meta(x) - 2.0 * peak_meta, 15.0, 40.0)

    f_thin = lambda x: cubic_snap(x, 0.15, 0.40, 0.065)
    x_thin = brentq(lambda x: f_thin(x) - 2.0 * 0.065, 0.41, 2.0)

    # valve: peak 25 kPa at 4 mL, valley 3.5 kPa (r = xv/xp solved for it)
    r_v = brentq(lambda r: r**2 * (1.5 - 0.5 * r) / (1.5 * r - 0.5) - 3.5 / 25.0, 1.5, 3.0)
    f_valve = lambda x: cubic_snap(x, 4.0, 4.0 * r_v, 25.0)
    x_valve = brentq(lambda x: f_valve(x) - 60.0, 4.0 * r_v, 40.0)

    f_swim = lambda x: cubic_snap(x, 4.0, 12.8, 30.0)
    x_swim = brentq(lambda x: f_swim(x) - 60.0, 12.8, 40.0)

    x_act = brentq(lambda y: bending_actuator(y) - 60.0, 1.0, 200.0)

    mat = dict(material="Elite Double 32", shear_modulus="0.36 MPa", radius="30 mm")
    base_geo = "phi=57.85 deg, t/R=0.075"
    return [
        ("metacap_fig1", f_meta, x_meta, 400, "dV_mL,P_kPa", dict(
            source="constructed smooth law (not FE output) with the shape of Fig. 1d (red) of "
                   "Jin, Yang et al. 2023, calibrated so the isothermal peak-onset Boyle snap "
                   "model gives the paper's four energies (V0 = 10 and 90 mL, P0 = 101.3 kPa) within 0.01 %; "
                   f"make_curves.metacap({meta_prm})",
            **mat,
            geometry=f"{base_geo}, phi_o=5.0 deg, phi_c=8.0 deg, t_c/R=0.133, phi_r=47.85 deg, "
                     "theta_r=35.0 deg, t_r/R=0.267",
            **{"class": "bistable"})),
        ("thin_cap", f_thin, x_thin, 300, "dV_over_R3,P_over_mu", dict(
            source="constructed illustrative law (not FE output) with the shape of Fig. 1d "
                   "(grey, thin cap) of Jin, Yang et al. 2023: cubic, peak P/mu=0.065 at "
                   "dV/R^3=0.15, positive valley at 0.40",
            **mat, geometry="uniform spherical cap, t/R=0.075, phi=57.85 deg",
            **{"class": "monostable"})),
        ("thick_cap", thick_cap, 0.7, 300, "dV_over_R3,P_over_mu", dict(
            source="constructed illustrative law (not FE output) with the shape of Fig. 1d "
                   "(green, thick cap) of Jin, Yang et al. 2023: P/mu = 2.5 x/(1+x/0.1) + "
                   "0.3 x^3, x = dV/R^3",
            **mat, geometry="uniform spherical cap, t/R=0.15, phi=57.85 deg",
            **{"class": "monotone"})),
        ("valve_cap", f_valve, x_valve, 300, "dV_mL,P_kPa", dict(
            source="constructed illustrative law (not FE output) for the monostable valve cap "
                   "of Fig. 5 of Jin, Yang et al. 2023: cubic, opening peak 25 kPa at 4 mL, "
                   f"valley 3.5 kPa at {4.0 * r_v:.4f} mL (the paper's ~3.5 kPa snap-back)",
            radius="30 mm",
            geometry=f"{base_geo}, t_c=8 mm, t_r=8 mm, phi_c=12 deg; aperture 3 mm",
            **{"class": "monostable"})),
        ("swimmer_cap", f_swim, x_swim, 300, "dV_mL,P_kPa", dict(
            source="constructed illustrative law (not FE output) for the bistable swimmer "
                   "metacap of Fig. 4c of Jin, Yang et al. 2023: cubic, peak 30 kPa at 4 mL, "
                   "valley at 12.8 mL",
            radius="30 mm", geometry=f"{base_geo}, t_r=8 mm, t_c=4 mm",
            **{"class": "bistable"})),
        ("bending_actuator", bending_actuator, x_act, 300, "dV_mL,P_kPa", dict(
            source="constructed illustrative law (not FE output) for the fin bending actuator "
                   "of Fig. 4d of Jin, Yang et al. 2023: P = 30 kPa (1 - exp(-dV/10 mL)) + "
                   "0.7 kPa/mL dV",
            geometry="pneumatic bending actuator driving the swimmer's fins",
            **{"class": "monotone"})),
    ]


# ------------------------------------------------------------------------------- checks

def report(laws):
    ok = True
    sps = {}
    for name, f, x_end, n, header, meta in laws:
        sp, v, p = spline_si(HERE / f"{name}.csv")
        sps[name] = (sp, v[-1])
        sv, spp = (RADIUS**3, MU) if header.startswith("dV_over") else (ML, KPA)
        xm = np.linspace(0.0, x_end, 20001)
        err = np.max(np.abs(sp(xm * sv) / spp - f(xm))) / np.max(np.abs(f(xm)))
        peaks, valleys, zeros = features(sp, v[-1])
        cls = law_class(sp, v[-1])
        E = sp.antiderivative()
        good = (cls == meta["class"] and p[0] == 0.0 and v[0] == 0.0 and np.all(np.diff(v) > 0)
                and len(peaks) <= 1 and len(valleys) <= 1 and len(zeros) <= 2 and err < 1e-5)
        ok &= good
        fmt = lambda pts: ", ".join(f"({q / ML:.4f} mL, {sp(q) / KPA:.4f} kPa)" for q in pts)
        print(f"\n{name}: {len(v)} rows, dV to {v[-1] / ML:.4f} mL, P to {p[-1] / KPA:.4f} kPa,"
              f" class {cls}, max spline error {err:.1e} of max|P|  {'OK' if good else 'FAIL'}")
        print(f"  peak {fmt(peaks) or '-'}; valley {fmt(valleys) or '-'}; zeros {fmt(zeros) or '-'}")
        if cls == "bistable":
            z, d = zeros[-1], zeros[0]
            print(f"  E(peak) = {E(peaks[0]) * 1e3:.4f} mJ, E(everted zero) = {E(z) * 1e3:.4f} mJ,"
                  f" barrier E(drop zero) - E(everted zero) = {(E(d) - E(z)) * 1e3:.4f} mJ")
    return ok, sps


def check_metacap(sp, v_end):
    ok = True
    print("\nmetacap_fig1 snap energies (table re-read, CubicSpline, isothermal, peak onset):")
    print("  P0 [Pa]  V0 [mL] quantity   model [mJ]  paper [mJ]  rel. error")
    paper = {10.0: (97.6, 19.3, 116.9), 90.0: (370.2, -10.3, 359.9)}
    for P0 in (101300.0, 101325.0):
        for V0 in (10.0, 90.0):
            r = snap(sp, v_end, V0 * ML, P0)
            model = (r["dE_air"] * 1e3, r["dE_cap"] * 1e3, (r["dE_air"] + r["dE_cap"]) * 1e3)
            for q, m, t in zip(("dE_air", "dE_cap", "dE_total"), model, paper[V0]):
                ok &= abs(m / t - 1) < 0.01
                print(f"  {P0:8.0f} {V0:6.0f}   {q:9s} {m:10.4f}  {t:10.1f}  {m / t - 1:+.3e}")
            print(f"  {'':8s} {'':6s}   onset ({r['vs'] / ML:.4f} mL, {r['Ps'] / KPA:.4f} kPa),"
                  f" landing ({r['vt'] / ML:.4f} mL, {r['Pt'] / KPA:.4f} kPa), stability onset "
                  f"{r['v_stab'] / ML:.4f} mL ({sp(r['v_stab']) / KPA:.4f} kPa)")
    # V0 sweep: every landing inside the table, moving smoothly with V0
    V0s = np.linspace(5.0, 200.0, 391)
    vt = np.array([snap(sp, v_end, V0 * ML)["vt"] / ML for V0 in V0s])
    jump = np.max(np.diff(vt))
    smooth = np.all(np.diff(vt) > 0) and jump < 0.5 and vt.max() < v_end / ML
    ok &= smooth
    print(f"  V0 sweep 5..200 mL (0.5 mL steps): landing {vt[0]:.3f} .. {vt[-1]:.3f} mL "
          f"(P {sp(vt[0] * ML) / KPA:.3f} .. {sp(vt[-1] * ML) / KPA:.3f} kPa), table ends at "
          f"{v_end / ML:.3f} mL, increasing, largest step {jump:.4f} mL  {'OK' if smooth else 'FAIL'}")
    return ok


def check_coupling(sps):
    """Swimmer cap + bending actuator at the cap's peak (information only)."""
    cap, v_cap = sps["swimmer_cap"]
    act, v_act = sps["bending_actuator"]
    xs = features(cap, v_cap)[0][0]
    Pp = float(cap(xs))
    yi = brentq(lambda y: act(y) - Pp, 0.0, v_act)
    total = xs + yi
    h = lambda x: act(total - x) - cap(x)
    g = np.linspace(xs * (1 + 1e-7), min(v_cap, total), 100001)
    hv = h(g)
    i = np.nonzero((hv[:-1] > 0) & (hv[1:] <= 0))[0]
    print(f"\nswimmer_cap + bending_actuator: point I cap {xs / ML:.3f} mL, actuator "
          f"{yi / ML:.3f} mL at {Pp / KPA:.3f} kPa")
    if len(i):
        x2 = brentq(h, g[i[0]], g[i[0] + 1])
        Ea = act.antiderivative()
        print(f"  point II cap {x2 / ML:.3f} mL, actuator {(total - x2) / ML:.3f} mL at "
              f"{cap(x2) / KPA:.3f} kPa; actuator releases "
              f"{(Ea(yi) - Ea(total - x2)) * 1e3:.3f} mJ")
    else:
        print("  no point II with a non-negative actuator volume")


def main(argv):
    prm = fit_metacap() if "--fit" in argv else METACAP_FIG1
    laws = build(prm)
    for name, f, x_end, n, header, meta in laws:
        x = grid(f, x_end, n)
        p = f(x)
        p[0] = 0.0
        print("wrote", write_csv(name, meta, header, x, p).name)
    ok, sps = report(laws)
    ok &= check_metacap(*sps["metacap_fig1"])
    check_coupling(sps)
    print("\nall checks passed" if ok else "\nSOME CHECKS FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
