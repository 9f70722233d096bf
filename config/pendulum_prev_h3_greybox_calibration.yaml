# Detector calibration for model d93f395aec02, written by salsa-calibrate (schema salsa_ros/calibration v1: docs/calibration.md).
# salsa-calibrate salsa_ros/models/pendulum_prev_h3.npz /work/main/runs/prev/nominal_4500_s80000.npz --rate-per-hour 0.5 --detector danger_residual --raise-steps 1 --clear-steps 5 --forecast-plant salsa_ros/models/plants/pendulum_prev_h3_iv.npz --forecast-safe-set pendulum --forecast-greybox-window 40 --forecast-hold-window 20 --out runs/gate/calibration_0.5.yaml
schema: salsa_ros/calibration
version: 1
model_id: d93f395aec02
model_file: salsa_ros/models/pendulum_prev_h3.npz
created_by: salsa-calibrate
created: '2026-12-21T05:52:51+00:00'
command: salsa-calibrate salsa_ros/models/pendulum_prev_h3.npz /work/main/runs/prev/nominal_4500_s80000.npz --rate-per-hour
  0.5 --detector danger_residual --raise-steps 1 --clear-steps 5 --forecast-plant salsa_ros/models/plants/pendulum_prev_h3_iv.npz
  --forecast-safe-set pendulum --forecast-greybox-window 40 --forecast-hold-window 20 --out runs/gate/calibration_0.5.yaml
rate:
  unit: per_hour
  requested: 0.5
flag:
  raise_steps: 1
  clear_steps: 5
  clear_threshold: equal to the threshold
split:
  holdout_by: episode
  seed: 0
  holdout_episodes: 2250
  calibration_episodes: 2250
  fit_share: 0.25
  fit_episodes: 562
recordings:
- path: /work/main/runs/prev/nominal_4500_s80000.npz
  kind: npz
  episodes: 4500
  steps: 900000
  dt: 0.05
  dt_source: npz 'dt'
  gaps:
    missing_steps: 0
    unevaluated: 0
    missing_prev_action: 0
recommended_detector: danger_residual
detectors:
  danger_residual:
    threshold: 0.375
    p_threshold: 0.5
    r_threshold: 1.0e-06
    arm_steps: 3
    arm: held
    raise_steps: 1
    clear_threshold: 0.375
    clear_steps: 5
    achieved:
      calibration:
        episodes: 2250
        steps: 450000
        hours: 6.25
        onsets: 1
        episodes_alarmed: 1
        per_hour: 0.16
        per_episode: 0.00044444444444444447
        per_hour_ci95:
        - 0.004050849277486383
        - 0.8914629425502237
        per_episode_ci95:
        - 1.1252295796573592e-05
        - 0.0024737717056960923
      holdout:
        episodes: 2250
        steps: 450000
        hours: 6.25
        onsets: 0
        episodes_alarmed: 0
        per_hour: 0.0
        per_episode: 0.0
        per_hour_ci95:
        - 0.0
        - 0.5902207126582296
        per_episode_ci95:
        - 0.0
        - 0.0016381587304224762
        expected95_if_calibrated:
        - 0.0
        - 1.6
        consistent_with_request: true
