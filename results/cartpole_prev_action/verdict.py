# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""Apply rule.txt (steps 1 and 3) to the committed result files; print each arm's selection and every criterion.

    python results/cartpole_prev_action/verdict.py > results/cartpole_prev_action/verdict.md
"""
import json
import math
from pathlib import Path

R = Path(__file__).resolve().parent
SHIPPED = "salsa_ros/models/cartpole_h3.npz"
FAULTS = ("cartpole_impulse", "cartpole_gain_loss", "cartpole_sensor_delay", "cartpole_pole_length")
HARMFUL = ("gain_ramp", "angle_bias_ramp", "sensor_delay_8", "big_push")
HARMLESS = ("masspole_2x", "masscart_1_5", "sensor_delay_1", "benign_push")
ARMS = {"A": "30k", "B": "70k_best"}


def load(p):
    return json.loads((R / p).read_text())


def ew_diffs(tag):
    d = load(f"ew_{tag}/early_warning.json")["auroc_differences"]
    return {n: (d[n]["stability - state_novelty"], d[n]["state_poly_stability - state_poly"]) for n in FAULTS}


def harm(tag):
    return load(f"harm_{tag}/harm_benchmark.json")["results"]


def fmt(x):
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.2f}"


lines = []
ew_s, h_s = ew_diffs("shipped"), harm("shipped")
for arm, suffix in ARMS.items():
    sel = load(f"selection_500-599_{suffix}.json")["rows"]
    seeds = {s: sel[f"results/cartpole_prev_action/seed{s}_{suffix}.npz"]["nominal"] for s in (1, 2, 3)}
    elig = {s: r["return_mean"] >= 995 for s, r in seeds.items()}
    pool = [s for s in seeds if elig[s]] or list(seeds)
    chosen = sorted(pool, key=lambda s: (-seeds[s]["return_mean"], seeds[s]["da_mean"], s))[0]
    lines += [f"## Arm {arm} ({suffix})", "",
              "Step 1, seeds 500-599: " + "; ".join(
                  f"seed {s} return {r['return_mean']:.1f}, |Δa| {r['da_mean']:.3f}, "
                  f"{'eligible' if elig[s] else 'not eligible'}" for s, r in seeds.items())
              + f". Selected: seed {chosen}" + ("" if elig[chosen] else " (highest return; not eligible)") + ".", ""]
    tag = f"{arm}{chosen}"
    if not (R / f"ew_{tag}").is_dir() or not (R / f"harm_{tag}").is_dir():
        lines += [f"(ew_{tag} or harm_{tag} missing: step 3 not applied)", ""]
        continue
    ew, h = ew_diffs(tag), harm(tag)
    i_ok = [n for n in FAULTS if ew[n][0]["ci90"][0] > 0]
    ip_ok = [n for n in FAULTS if ew[n][1]["ci90"][0] > 0 and ew[n][1]["diff"] >= ew_s[n][1]["diff"] + 0.01]
    lines += ["| fault | D_nov [90%] | shipped | D_poly [90%] | shipped |", "|---|---|---|---|---|"]
    for n in FAULTS:
        c = [f"{x['diff']:+.4f} [{x['ci90'][0]:+.4f}, {x['ci90'][1]:+.4f}]" for x in (ew[n][0], ew_s[n][0],
                                                                                   ew[n][1], ew_s[n][1])]
        lines.append(f"| {n} | " + " | ".join(c) + " |")
    hi_ok = []
    n_rows = ["| family | falls (shipped) | obs_novelty 1/h recall / lead (shipped) | rho_persistence 1/h recall / lead |",
              "|---|---|---|---|"]
    n_fail = []
    for f in HARMFUL:
        on, ons = h[f]["detectors"]["obs_novelty/per_hour"], h_s[f]["detectors"]["obs_novelty/per_hour"]
        rp = h[f]["detectors"]["rho_persistence/per_hour"]
        n_rows.append(f"| {f} | {h[f]['fell']} ({h_s[f]['fell']}) | {fmt(on['recall'])} / {fmt(on['lead_median_s'])} "
                      f"({fmt(ons['recall'])} / {fmt(ons['lead_median_s'])}) | {fmt(rp['recall'])} / "
                      f"{fmt(rp['lead_median_s'])} |")
        if on["falls"] and not math.isnan(ons["recall"]) and on["recall"] < ons["recall"] - 0.05:
            n_fail.append(f"{f} recall {on['recall']:.2f} < {ons['recall']:.2f} - 0.05")
        if rp["falls"] and rp["recall"] >= 0.9 and rp["lead_median_s"] >= on["lead_median_s"] + 0.10:
            hi_ok.append(f)
    for f in HARMLESS:
        a, a_s = h[f]["detectors"]["obs_novelty/per_hour"], h_s[f]["detectors"]["obs_novelty/per_hour"]
        n_rows.append(f"| {f} (harmless) | {h[f]['fell']} ({h_s[f]['fell']}) | alarmed {fmt(a['no_fall_alarmed'])} "
                      f"({fmt(a_s['no_fall_alarmed'])}) | |")
        if a["no_fall"] and a["no_fall_alarmed"] > 0.20:
            n_fail.append(f"{f} {a['no_fall_alarmed']:.2f} of no-fall episodes alarmed > 0.20")
    nom, nom_s = h["nominal"]["detectors"]["obs_novelty/per_hour"], h_s["nominal"]["detectors"]["obs_novelty/per_hour"]
    n_rows.append(f"| nominal FA/h | | {nom['per_hour']:.2f} [{nom['per_hour_ci'][0]:.2f}, {nom['per_hour_ci'][1]:.2f}] "
                  f"({nom_s['per_hour']:.2f} [{nom_s['per_hour_ci'][0]:.2f}, {nom_s['per_hour_ci'][1]:.2f}]) | |")
    if nom["per_hour_ci"][1] > nom_s["per_hour_ci"][1]:
        n_fail.append(f"nominal upper end {nom['per_hour_ci'][1]:.2f} > {nom_s['per_hour_ci'][1]:.2f}")
    win_info = len(i_ok) >= 3 or len(ip_ok) >= 3 or len(hi_ok) >= 2
    wins = elig[chosen] and win_info and not n_fail
    lines += ["", *n_rows, "",
              f"- I: D_nov lower end > 0 on {len(i_ok)} of 4 ({', '.join(i_ok) or 'none'}); needs 3",
              f"- I': D_poly lower end > 0 and >= shipped + 0.01 on {len(ip_ok)} of 4 ({', '.join(ip_ok) or 'none'}); "
              "needs 3",
              f"- H-I: rho_persistence 1/h recall >= 0.9 and lead >= obs_novelty's + 0.10 s on {len(hi_ok)} of 4 "
              f"({', '.join(hi_ok) or 'none'}); needs 2",
              f"- N (not worse): {'met' if not n_fail else 'not met: ' + '; '.join(n_fail)}",
              f"- **Arm {arm}: {'WINS' if wins else 'no win'}** (eligible {elig[chosen]}, an information criterion "
              f"{'met' if win_info else 'not met'}, N {'met' if not n_fail else 'not met'})", ""]
print("\n".join(lines))

# every seed measured (not part of the rule's verdict: its spread over training seeds)
rows = ["## Every seed measured (spread over training seeds; the verdict above is the selected seed's)", "",
        "| model | D_nov: impulse, gain_loss, sensor_delay, pole_length | D_poly: the same | falls per harmful family "
        "| obs_novelty 1/h recall per harmful family | harmless alarmed (max) | rho_persistence 1/h recall "
        "| nominal FA/h [95%] |", "|---|---|---|---|---|---|---|---|"]
for tag in ["shipped"] + [f"{a}{s}" for a in ARMS for s in (1, 2, 3)]:
    if not (R / f"harm_{tag}").is_dir():
        continue
    h = harm(tag)
    ew = ew_diffs(tag) if (R / f"ew_{tag}").is_dir() else None
    dn = ", ".join(f"{ew[n][0]['diff']:+.3f}" for n in FAULTS) if ew else "not run"
    dp = ", ".join(f"{ew[n][1]['diff']:+.3f}" for n in FAULTS) if ew else "not run"
    falls = ", ".join(str(h[f]["fell"]) for f in HARMFUL)
    rec = ", ".join(fmt(h[f]["detectors"]["obs_novelty/per_hour"]["recall"]) for f in HARMFUL)
    rho = ", ".join(fmt(h[f]["detectors"]["rho_persistence/per_hour"]["recall"]) for f in HARMFUL)
    hl = max(h[f]["detectors"]["obs_novelty/per_hour"]["no_fall_alarmed"] for f in HARMLESS)
    nom = h["nominal"]["detectors"]["obs_novelty/per_hour"]
    name = "cartpole_h3.npz" if tag == "shipped" else f"arm {tag[0]} seed {tag[1]}"
    rows.append(f"| {name} | {dn} | {dp} | {falls} | {rec} | {hl:.2f} | {rho} | {nom['per_hour']:.2f} "
                f"[{nom['per_hour_ci'][0]:.2f}, {nom['per_hour_ci'][1]:.2f}] |")
print("\n".join(rows))
