# Parameters of the three salsa_ros nodes on Pendulum, keyed by node name.
#   ros2 run salsa_ros sim        --ros-args --params-file config/pendulum.yaml
#   ros2 run salsa_ros controller --ros-args --params-file config/pendulum.yaml
#   ros2 run salsa_ros monitor    --ros-args --params-file config/pendulum.yaml
# model_file is relative to the working directory; give an absolute path (or
# -p model_file:=...) when running from elsewhere.
monitor:
  ros__parameters:
    model_file: salsa_ros/models/pendulum_h3.pt
    expected_obs_dim: 3
    expected_action_dim: 1
    observation_topic: /salsa/observation
    action_topic: /salsa/action
    episode_topic: /salsa/episode
    output_prefix: /salsa
    qos_reliability: reliable
    qos_depth: 100             # deep: a burst is evaluated late rather than dropped
    # Risk detector, calibrated for pendulum_h3.pt (model 6757dd0a0057) by
    # `python -m salsa_ros.benchmark early-warning --model salsa_ros/models/pendulum_h3.pt`
    # on calibration seeds only (config/early_warning.yaml, results on disjoint test seeds in
    # bench/results/early_warning.md). 'salsa' is a logistic combination of rho(I+A), rho(A),
    # Im, Kreiss, action-Jacobian radius, manifold gap and action residual; its score is in
    # log-odds and 0.565 alarms on 5% of nominal calibration episodes. For the plain rho
    # threshold use: detector rho_persistence, raise/clear_threshold 1.1315, raise_steps 1
    # (rho(I+A) of this model sits near 1.0 upright, so 1.0 would alarm all the time).
    detector: salsa
    raise_threshold: 0.565
    clear_threshold: 0.565
    raise_steps: 1
    clear_steps: 5
    kreiss_every: 20
    action_diagnostics: true
    diagnostics_rate: 1.0
    stale_timeout: 2.0
    executor: single

controller:
  ros__parameters:
    model_file: salsa_ros/models/pendulum_h3.pt
    expected_obs_dim: 3
    expected_action_dim: 1
    observation_topic: /salsa/observation
    action_topic: /salsa/action
    episode_topic: /salsa/episode
    qos_depth: 10

sim:
  ros__parameters:
    env_id: salsa/Pendulum-v0
    env_kwargs: "{}"
    mode: lockstep             # or realtime (rate_hz, zero-order hold)
    rate_hz: 20.0              # Pendulum's dt = 0.05 s
    republish_period: 0.2
    seed: 0
    max_episodes: 0            # 0: run until stopped
    default_action: [0.0]
    observation_topic: /salsa/observation
    action_topic: /salsa/action
    reward_topic: /salsa/reward
    episode_topic: /salsa/episode
    qos_depth: 10
    # Faults (salsa_ros/faults.py); steps within an episode.
    fault_zero_action: ""      # e.g. "120:160": control loss for steps [120, 160)
    fault_param_changes: ""    # e.g. "g=15.0@100, m=1.5@100"
    fault_action_gain: [1.0]
    fault_action_bias: [0.0]
    fault_obs_noise_std: 0.0
    fault_episodes: ""         # e.g. "1, 3"; "" for every episode
