# Parameters of the three salsa_ros nodes on the continuous CartPole, keyed by node name.
#   ros2 run salsa_ros {sim,controller,monitor} --ros-args --params-file config/cartpole.yaml
# The shipped model: salsa_ros/models/cartpole_h3.npz (model_id e5956aac28e2; MODELS.md).
# Detector (issue 27; BENCHMARKS.md "Harm-aware benchmark: CartPole"): obs_novelty, the density of s_t itself,
# fitted label-free and set by salsa-calibrate at 1 false alarm per hour of nominal operation
# (config/cartpole_calibration.yaml: 3000 nominal episodes, 8.3 h, of the benchmark's protocol -- force
# disturbance N(0, 0.2^2) N and sensor noise -- reset seeds 7400000+, made by
#   python -m salsa_ros.tools.harm_scenarios_cartpole --episodes 3000 --out runs/cp_nominal_rec8.npz
#   salsa-calibrate salsa_ros/models/cartpole_h3.npz runs/cp_nominal_rec8.npz --rate-per-hour 1 \
#       --detector obs_novelty,nominal_density,rho_persistence,residual --raise-steps 1 --clear-steps 5 --out ...
# ). Measured: 1.20 false alarms per hour [95% 0.39, 2.80] on salsa-calibrate's held-out 4.17 h, and 1.00/h
# [0.12, 3.61] on the harm-aware benchmark's 2 h of nominal test operation (every step from the reset;
# `salsa-benchmark harm-cartpole`, test seeds disjoint): at the 1/h asked for, the upper ends above it. On the
# benchmark's families: recall 1.00 before every termination of the four harmful ones, median leads 1.01 s
# (actuator gain ramp), 2.61 s (angle-bias ramp), 0.26 s (sensing delay 8 steps), 0.12 s (big push; the simulator-plant
# forecast's ceiling is 0.13 s), 0 of 400 harmless-change episodes alarmed. The warnings are the state's:
# rho_persistence calibrated the same way catches 26-60% of the falls; the old alarm of this file
# (rho_persistence above 1.0685 for 2 steps) raised 133.5 alarms per hour of that operation and alarmed on
# 67% of the 1-step sensing delays. Picked by the rule in docs/danger.md (CartPole). calibration_file
# config/<name> falls back to the package's own config/ (source tree or colcon install), as model_file does.
/**/monitor:
  ros__parameters:
    model_file: salsa_ros/models/cartpole_h3.npz
    expected_obs_dim: 4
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
    dt: 0.02                  # s per step (CartPole's tau), written into record_path for salsa-analyze
    calibration_file: config/cartpole_calibration.yaml
    detector: obs_novelty
    raise_threshold: 7.972153575045381
    clear_threshold: 7.972153575045381
    raise_steps: 1
    clear_steps: 5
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
    wait_for_subscribers: 2    # start episode 0 once the monitor and the controller both hear the
                               # observations: nothing is lost to a late joiner (start the nodes in any order)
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
