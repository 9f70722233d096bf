# Parameters of the three salsa_ros nodes on the continuous CartPole, keyed by node name.
#   ros2 run salsa_ros {sim,controller,monitor} --ros-args --params-file config/cartpole.yaml
# The shipped model: salsa_ros/models/cartpole_h3.npz (model_id e5956aac28e2; MODELS.md).
# Detector: rho_persistence on rho(I+A), raise above 1.0685 for 2 steps, the threshold and k the early-warning
# benchmark calibrated for this model at 5 % of nominal episodes (bench/results/early_warning_cartpole/: 300
# calibration episodes per scenario, 500 steps, force disturbance N(0, 0.2^2) N and sensor noise). On its test seeds that
# threshold alarmed on 10.5 % of nominal episodes (53 alarm onsets per hour), and caught 100 % of pole-length
# changes (median lead 2.4 s), 97-98 % of pushes and sensing delays, 51 % of actuator gain losses; rho alone
# ranks steps poorly there (AUROC 0.11-0.66), and a state-novelty score does better (docs/early_warning.md).
# Without noise (this sim's default), balancing: rho(I+A) per step median 1.034, q95 1.051, with single steps up
# to 1.10 near the episode's start; the largest 2-step-sustained value is 1.0605 (seeds 2000-2019) and 1.0615
# (held-out seeds 3000-3099, 0 of 100 episodes raise the flag), a margin of 0.007 under the threshold
# (bench/results/cartpole_config_thresholds.json, command inside). Noise, or k = 1, would raise it.
# Before 2026-12-18 this file raised at 1.0 for 10 steps, which every nominal episode does.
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
    detector: rho_persistence
    raise_threshold: 1.0685
    clear_threshold: 1.0685
    raise_steps: 2             # 0.04 s at CartPole's 50 Hz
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
