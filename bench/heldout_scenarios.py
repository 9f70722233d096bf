# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""The shipped early-warning calibration on scenarios it never saw (ew_benchmark.HELDOUT_SCENARIOS).

For each held-out scenario: 200 test episodes (seeds disjoint from every calibration and test seed of the
benchmark), every detector of config/early_warning.yaml scored with its shipped weights and threshold:
per-step AUROC of "failure within H steps" (no positive before the onset) with a 95% bootstrap interval
over episodes, and at the calibrated threshold the recall of failures, the median lead and the share of
recovered episodes that alarmed. Channels as in docs/early_warning.md: stability (no residual),
command/execution mismatch (residual), combined (salsa), and the baselines.

    .venv/bin/python bench/heldout_scenarios.py --json bench/results/heldout_scenarios.json
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

DETECTORS = ("stability", "residual", "salsa", "action_diff", "action_norm", "state_novelty", "state_logistic",
             "state_poly", "state_poly_stability", "rho_persistence", "gap")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n-test", type=int, default=200)
    ap.add_argument("--boot", type=int, default=500, help="bootstrap resamples over episodes")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    from salsa_ros import load_model
    from salsa_ros.runtime import detectors as D
    from salsa_ros.tools import ew_metrics as M
    from salsa_ros.tools import ew_scenarios as S
    from salsa_ros.tools.ew_benchmark import HELDOUT_SCENARIOS, EWConfig, _seeds
    cal_path = REPO / "config" / "early_warning.yaml"
    import yaml
    cal_doc = yaml.safe_load(cal_path.read_text())
    model = load_model(REPO / "salsa_ros" / "models" / "pendulum_h3.npz")
    cal = D.load_calibration(cal_path, model.model_id)
    H = int(cal_doc.get("horizon", 20))
    cfg = EWConfig(n_test=a.n_test)
    out = {"model_id": model.model_id, "calibration": str(cal_path.relative_to(REPO)), "horizon": H,
           "n_test": a.n_test, "scenarios": {}}
    rng = np.random.default_rng(0)
    for name in HELDOUT_SCENARIOS:
        t0 = time.time()
        ep = S.simulate(name, model, _seeds(cfg, name, True))
        fx = D.FeatureExtractor(model, env="pendulum", kreiss_every=0)
        feats = fx.batch(ep.obs, ep.prev_action)
        res = {"episodes": int(len(ep.seeds)), "scored": int(ep.valid.sum()), "failed": int(ep.failed.sum()),
               "recovered": int((ep.valid & (ep.t_fail < 0)).sum()), "detectors": {}}
        idx = np.flatnonzero(ep.valid)
        for det_name in DETECTORS:
            if det_name not in cal:
                continue
            det = D.detector_from_params(det_name, cal[det_name])
            s = det.score_batch(feats)
            sm = M.step_metrics(s, ep.window_start, ep.window_end, ep.t_fail, H, ep.t_onset)
            boots = []
            for _ in range(a.boot):
                b = rng.choice(idx, size=idx.size, replace=True)
                boots.append(M.step_metrics(s[b], ep.window_start[b], ep.window_end[b], ep.t_fail[b], H,
                                            ep.t_onset[b])["auroc"])
            thr = float(cal[det_name]["threshold"])
            ev = M.events(s, thr, ep.window_start, ep.window_end, ep.t_onset, ep.t_fail)
            rec = ep.valid & (ep.t_fail < 0)
            mx = M.episode_max(s, ep.window_start, ep.window_end)
            res["detectors"][det_name] = {
                "auroc": sm["auroc"], "auroc_ci95": [float(np.nanpercentile(boots, 2.5)),
                                                     float(np.nanpercentile(boots, 97.5))],
                "recall": float(ev.detected[ev.failed].mean()) if ev.failed.any() else None,
                "lead_median_steps": float(np.nanmedian(ev.lead_steps)) if np.isfinite(ev.lead_steps).any() else None,
                "recovered_alarmed": float((mx[rec] > thr).mean()) if rec.any() else None}
        res["wall_s"] = round(time.time() - t0, 1)
        out["scenarios"][name] = res
        print(f"{name}: {res['scored']} scored, {res['failed']} fell, {res['recovered']} recovered")
        for k, v in res["detectors"].items():
            print(f"  {k:22s} AUROC {v['auroc']:.3f} [{v['auroc_ci95'][0]:.3f}, {v['auroc_ci95'][1]:.3f}]  "
                  f"recall {v['recall']}  lead {v['lead_median_steps']}  recovered alarmed {v['recovered_alarmed']}")
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
