# Parameters of the three salsa_ros nodes on Pendulum, keyed by node name.
#   ros2 run salsa_ros sim        --ros-args --params-file config/pendulum.yaml
#   ros2 run salsa_ros controller --ros-args --params-file config/pendulum.yaml
#   ros2 run salsa_ros monitor    --ros-args --params-file config/pendulum.yaml
# model_file is relative to the working directory; give an absolute path (or
# -p model_file:=...) when running from elsewhere.
/**/monitor:
  ros__parameters:
    model_file: salsa_ros/models/pendulum_h3.npz
    expected_obs_dim: 3
    expected_action_dim: 1
    observation_topic: salsa/observation
    # the executed action the sim publishes (after faults and clipping): on a robot, the actuator
    # feedback (JointState effort, the hardware interface's state). Fed the command instead, the residual
    # channel (executed minus predicted) is 0 by construction and blind to every actuator fault.
    action_topic: salsa/executed_action
    episode_topic: salsa/episode
    output_prefix: salsa
    # reliable here: with our own sim in lockstep every observation must arrive. The node's default,
    # best_effort, also accepts sensor-data (best-effort) publishers of other stacks.
    qos_reliability: reliable
    qos_depth: 1000            # deep: a burst (or a stall under load) is evaluated late rather than dropped
    dt: 0.05                  # s per step (Pendulum's dt), written into record_path for salsa-analyze
    # Risk detector 'salsa', calibrated for pendulum_h3.npz (model ed564bf1119a) by
    # `salsa-benchmark early-warning --n-cal 300 --write-config` on calibration seeds only
    # (config/early_warning.yaml; results on disjoint test seeds in bench/results/early_warning.md).
    # It is a logistic combination of two channels: stability (rho(I+A), rho(A), Im, action-Jacobian
    # radius, manifold gap) and command/execution mismatch (predicted vs executed action: an actuator
    # check), plus the predicted action change. Its score is in log-odds; 0.7148 alarms on 5% of
    # nominal calibration episodes (test: 5.5% of episodes; measured live through this node on 400
    # nominal test episodes: 11.7 alarm onsets per hour of upright operation, 95% CI [7.4, 17.6],
    # BENCHMARKS.md). Which channel carries which warning: docs/early_warning.md.
    detector: salsa
    raise_threshold: 0.7148
    clear_threshold: 0.7148
    raise_steps: 1
    clear_steps: 5
    kreiss_every: 20
    action_diagnostics: true
    diagnostics_rate: 1.0
    stale_timeout: 2.0
    executor: single
    # Chatter readout (report.chatter, issue 26): share of sign reversals of the executed torque's change
    # over 40 reversal opportunities (2 s), changes <= 0.1 of the half-range (0.2 N·m) not counted; WARN above
    # 0.75 (between a random sign sequence, 0.5, and alternation at every step, 1.0), calibrated on seeds
    # 2000-2019 (results/pendulum_smooth/selection_rule.txt); held-out test in tests/test_chatter.py.
    chatter_window: 40
    chatter_deadband: 0.1
    chatter_warn: 0.75

/**/controller:
  ros__parameters:
    model_file: salsa_ros/models/pendulum_h3.npz
    expected_obs_dim: 3
    expected_action_dim: 1
    observation_topic: salsa/observation
    action_topic: salsa/action
    episode_topic: salsa/episode
    qos_reliability: reliable
    qos_depth: 1000            # deep writer history: a slow reliable reader (the monitor under load) catches up, loses nothing

/**/sim:
  ros__parameters:
    env_id: salsa/Pendulum-v0
    env_kwargs: "{}"
    mode: lockstep             # or realtime (rate_hz, zero-order hold)
    rate_hz: 20.0              # Pendulum's dt = 0.05 s
    republish_period: 0.2
    seed: 0
    max_episodes: 0            # 0: run until stopped
    wait_for_subscribers: 2    # start episode 0 once the monitor and the controller both hear the
                               # observations: nothing is lost to a late joiner (start the nodes in any order)
    default_action: [0.0]
    observation_topic: salsa/observation
    action_topic: salsa/action
    reward_topic: salsa/reward
    episode_topic: salsa/episode
    qos_depth: 1000            # deep writer history: a slow reliable reader (the monitor under load) catches up, loses nothing
    # Faults (salsa_ros/tools/faults.py); steps within an episode.
    fault_zero_action: ""      # e.g. "120:160": control loss for steps [120, 160)
    fault_param_changes: ""    # e.g. "g=15.0@100, m=1.5@100"
    fault_action_gain: [1.0]
    fault_action_bias: [0.0]
    fault_obs_noise_std: 0.0
    fault_episodes: ""         # e.g. "1, 3"; "" for every episode
