# Parameters of the three salsa_ros nodes on BipedalWalker-v3, keyed by node name.
#   ros2 run salsa_ros {sim,controller,monitor} --ros-args --params-file config/bipedalwalker.yaml
# The shipped model: salsa_ros/models/bipedalwalker_h6.npz (h = 6, model_id eeafbef4b026; MODELS.md), 309.6 ± 16.0
# on seeds 0-99. No early-warning calibration exists for it: the monitor runs the built-in rho_persistence
# detector on rho(I+A). Raise 1.14 for 3 steps: above the largest 3-step-sustained rho(I+A) (1.134) of the 20
# nominal walks (no fall, return >= 200) among seeds 2000-2019; clear below 1.10 (above 95 % of their steps,
# q95 1.083) for 25 steps. Held-out seeds 3000-3099: 8 of the 99 nominal walks raise it (plan for about one
# walk in twelve), and so does the one fall, 22 steps (0.44 s) before the hull touches the ground, while the
# walker is already falling. That is one event and no state baseline was compared: a departure flag with a
# measured nominal rate, not an early warning. Evidence and command: results/bipedal_h6_s1/thresholds.json.
# Measured per hour of all nominal operation (the harm-aware benchmark's nominal test episodes; BENCHMARKS.md
# "Harm-aware benchmark: BipedalWalker"): 10.07 false alarms per hour [95% 5.20, 17.59], above issue 27's 1/h.
/**/monitor:
  ros__parameters:
    model_file: salsa_ros/models/bipedalwalker_h6.npz
    expected_obs_dim: 24
    expected_action_dim: 4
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
    dt: 0.02                  # s per step (Box2D: 1/FPS), written into record_path for salsa-analyze
    detector: rho_persistence
    raise_threshold: 1.14
    clear_threshold: 1.10
    raise_steps: 3             # 0.06 s at 50 Hz
    clear_steps: 25
    kreiss_every: 50
    action_diagnostics: true
    diagnostics_rate: 1.0
    stale_timeout: 2.0
    executor: single

/**/controller:
  ros__parameters:
    model_file: salsa_ros/models/bipedalwalker_h6.npz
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
    wait_for_subscribers: 2    # start episode 0 once the monitor and the controller both hear the
                               # observations: nothing is lost to a late joiner (start the nodes in any order)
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
