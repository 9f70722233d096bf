# Parameters of the three salsa_ros nodes on BipedalWalker-v3, keyed by node name.
#   ros2 run salsa_ros {sim,controller,monitor} --ros-args --params-file config/bipedalwalker.yaml
# The shipped model: salsa_ros/models/bipedalwalker_h4.npz (MODELS.md): the best checkpoint of a run stopped
# at 166k of 1e6 steps; it stands still (-17.6 on seeds 0-99) and does not walk. Its readouts carry no
# stability information: rho(I+A) is 3.49-3.50 on every step of 10 nominal episodes (seeds 2000-2009, not the
# evaluation seeds), the free part of A_t that never acts on the latent (docs/readouts.md). The monitor runs
# rho_persistence with a threshold above all of that, so it flags only departures from this standing policy.
/**/monitor:
  ros__parameters:
    model_file: salsa_ros/models/bipedalwalker_h4.npz
    expected_obs_dim: 24
    expected_action_dim: 4
    observation_topic: salsa/observation
    action_topic: salsa/action
    episode_topic: salsa/episode
    output_prefix: salsa
    # reliable here: with our own sim in lockstep every observation must arrive. The node's default,
    # best_effort, also accepts sensor-data (best-effort) publishers of other stacks.
    qos_reliability: reliable
    qos_depth: 1000            # deep: a burst (or a stall under load) is evaluated late rather than dropped
    detector: rho_persistence
    raise_threshold: 3.55
    clear_threshold: 3.52
    raise_steps: 3             # 0.06 s at 50 Hz
    clear_steps: 25
    kreiss_every: 50
    action_diagnostics: true
    diagnostics_rate: 1.0
    stale_timeout: 2.0
    executor: single

/**/controller:
  ros__parameters:
    model_file: salsa_ros/models/bipedalwalker_h4.npz
    expected_obs_dim: 24
    expected_action_dim: 4
    observation_topic: salsa/observation
    action_topic: salsa/action
    episode_topic: salsa/episode
    qos_reliability: reliable
    qos_depth: 1000            # deep writer history: a slow reliable reader (the monitor under load) catches up, loses nothing

/**/sim:
  ros__parameters:
    env_id: BipedalWalker-v3
    env_kwargs: "{}"
    mode: lockstep
    rate_hz: 50.0              # BipedalWalker runs at 50 FPS
    republish_period: 0.2
    seed: 0
    max_episodes: 0
    default_action: [0.0, 0.0, 0.0, 0.0]
    observation_topic: salsa/observation
    action_topic: salsa/action
    reward_topic: salsa/reward
    episode_topic: salsa/episode
    qos_depth: 1000            # deep writer history: a slow reliable reader (the monitor under load) catches up, loses nothing
    fault_zero_action: ""
    fault_param_changes: ""
    fault_action_gain: [1.0, 1.0, 1.0, 1.0]
    fault_action_bias: [0.0, 0.0, 0.0, 0.0]
    fault_obs_noise_std: 0.0
    fault_episodes: ""
