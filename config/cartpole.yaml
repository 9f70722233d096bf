# Parameters of the three salsa_ros nodes on the continuous CartPole, keyed by node name.
#   ros2 run salsa_ros {sim,controller,monitor} --ros-args --params-file config/cartpole.yaml
# model_file is relative to the working directory (no CartPole model ships yet:
# train one with salsa-train and point model_file at it).
/**/monitor:
  ros__parameters:
    model_file: salsa_ros/models/cartpole_h3.npz
    expected_obs_dim: 4
    expected_action_dim: 1
    observation_topic: salsa/observation
    action_topic: salsa/action
    episode_topic: salsa/episode
    output_prefix: salsa
    # reliable here: with our own sim in lockstep every observation must arrive. The node's default,
    # best_effort, also accepts sensor-data (best-effort) publishers of other stacks.
    qos_reliability: reliable
    qos_depth: 1000            # deep: a burst (or a stall under load) is evaluated late rather than dropped
    detector: rho_persistence
    raise_threshold: 1.0
    clear_threshold: 0.98
    raise_steps: 10            # 0.2 s at CartPole's 50 Hz
    clear_steps: 20
    kreiss_every: 50
    action_diagnostics: true
    diagnostics_rate: 1.0
    stale_timeout: 2.0
    executor: single

/**/controller:
  ros__parameters:
    model_file: salsa_ros/models/cartpole_h3.npz
    expected_obs_dim: 4
    expected_action_dim: 1
    observation_topic: salsa/observation
    action_topic: salsa/action
    episode_topic: salsa/episode
    qos_reliability: reliable
    qos_depth: 1000            # deep writer history: a slow reliable reader (the monitor under load) catches up, loses nothing

/**/sim:
  ros__parameters:
    env_id: salsa/ContinuousCartPole-v0
    env_kwargs: "{}"
    mode: lockstep
    rate_hz: 50.0              # CartPole's tau = 0.02 s
    republish_period: 0.2
    seed: 0
    max_episodes: 0
    default_action: [0.0]
    observation_topic: salsa/observation
    action_topic: salsa/action
    reward_topic: salsa/reward
    episode_topic: salsa/episode
    qos_depth: 1000            # deep writer history: a slow reliable reader (the monitor under load) catches up, loses nothing
    fault_zero_action: ""
    fault_param_changes: ""
    fault_action_gain: [1.0]
    fault_action_bias: [0.0]
    fault_obs_noise_std: 0.0
    fault_episodes: ""
