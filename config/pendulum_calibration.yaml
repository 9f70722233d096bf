# Detector calibration for model ed564bf1119a, written by salsa-calibrate (schema salsa_ros/calibration v1: docs/calibration.md).
# salsa-calibrate salsa_ros/models/pendulum_h3.npz runs/pendulum_sim_nominal_2200_s80000.npz --rate-per-hour 1 --detector danger_residual --raise-steps 1 --clear-steps 5 --forecast-plant salsa_ros/models/plants/pendulum_h3_sim.npz --forecast-safe-set pendulum --out config/pendulum_calibration.yaml --no-progress
schema: salsa_ros/calibration
version: 1
model_id: ed564bf1119a
model_file: salsa_ros/models/pendulum_h3.npz
created_by: salsa-calibrate
created: '2026-12-20T22:41:50+00:00'
command: salsa-calibrate salsa_ros/models/pendulum_h3.npz runs/pendulum_sim_nominal_2200_s80000.npz --rate-per-hour 1 --detector
  danger_residual --raise-steps 1 --clear-steps 5 --forecast-plant salsa_ros/models/plants/pendulum_h3_sim.npz --forecast-safe-set
  pendulum --out config/pendulum_calibration.yaml --no-progress
rate:
  unit: per_hour
  requested: 1.0
flag:
  raise_steps: 1
  clear_steps: 5
  clear_threshold: equal to the threshold
split:
  holdout_by: episode
  seed: 0
  holdout_episodes: 1100
  calibration_episodes: 1100
  fit_share: 0.25
  fit_episodes: 275
recordings:
- path: runs/pendulum_sim_nominal_2200_s80000.npz
  kind: npz
  episodes: 2200
  steps: 440000
  dt: 0.05
  dt_source: npz 'dt'
  gaps:
    missing_steps: 0
    unevaluated: 0
    missing_prev_action: 0
recommended_detector: danger_residual
detectors:
  danger_residual:
    threshold: 0.125
    p_threshold: 0.5
    r_threshold: 1.0e-06
    arm_steps: 5
    arm: held
    raise_steps: 1
    clear_threshold: 0.125
    clear_steps: 5
    achieved:
      calibration:
        episodes: 1100
        steps: 220000
        hours: 3.0555555555555554
        onsets: 1
        episodes_alarmed: 1
        per_hour: 0.32727272727272727
        per_episode: 0.0009090909090909091
        per_hour_ci95:
        - 0.008285828067585784
        - 1.8234469279436394
        per_episode_ci95:
        - 2.301592420617948e-05
        - 0.005054617441801909
      holdout:
        episodes: 1100
        steps: 220000
        hours: 3.0555555555555554
        onsets: 2
        episodes_alarmed: 2
        per_hour: 0.6545454545454545
        per_episode: 0.0018181818181818182
        per_hour_ci95:
        - 0.07926849115984312
        - 2.36444323670966
        per_episode_ci95:
        - 0.00022026614768132964
        - 0.006552318547771124
        expected95_if_calibrated:
        - 0.0
        - 3.272727272727273
        consistent_with_request: true
