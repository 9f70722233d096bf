/**/monitor:
  ros__parameters:
    model_file: salsa_ros/models/pendulum_prev_h3.npz
    detector: danger_residual
    raise_threshold: 0.5
    forecast_plant: runs/cand/pendulum_prev_h3_iv.npz
    forecast_safe_set: pendulum
    forecast_horizon: 25
    forecast_members: 8
    forecast_greybox_window: 40
    forecast_hold_window: 20
