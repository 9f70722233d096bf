# Parameters of the three salsa_ros nodes on LunarLanderContinuous-v3, keyed by node name.
#   ros2 run salsa_ros {sim,controller,monitor} --ros-args --params-file config/lunarlander.yaml
# The shipped model: salsa_ros/models/lunarlander_h3.npz (training seed 2, model_id 6ea28160e5d1; MODELS.md).
# No early-warning calibration exists for it: the monitor runs the built-in rho_persistence detector on
# rho(I+A). Raise 1.30 for 3 steps: above the largest 3-step-sustained rho(I+A) (1.296) of the 17 nominal
# landings (return >= 200, no crash) among seeds 2000-2019; clear below 1.10 (above 95 % of their steps,
# q95 1.07) for 25 steps. Checked on held-out seeds 3000-3099: 0 of the 90 nominal landings raise it, and
# neither do the 2 crashes there (it flags departures from what nominal landings do, it does not predict
# crashes).
# Evidence and command: results/lunarlander_h3_seeds/thresholds.json.
# Measured per hour of all nominal operation (the harm-aware benchmark's nominal test episodes, every step from
# the reset; BENCHMARKS.md "Harm-aware benchmark: LunarLander"): 4.87 false alarms per hour [95% 1.79, 10.59],
# above issue 27's 1/h; no detector there reaches it with useful recall, so this file has no danger alarm.
/**/monitor:
  ros__parameters:
    model_file: salsa_ros/models/lunarlander_h3.npz
    expected_obs_dim: 8
    expected_action_dim: 2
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
    raise_threshold: 1.30
    clear_threshold: 1.10
    raise_steps: 3             # 0.06 s at LunarLander's 50 Hz
    clear_steps: 25
    kreiss_every: 50
    action_diagnostics: true
    diagnostics_rate: 1.0
    stale_timeout: 2.0
    executor: single

/**/controller:
  ros__parameters:
    model_file: salsa_ros/models/lunarlander_h3.npz
    expected_obs_dim: 8
    expected_action_dim: 2
    observation_topic: salsa/observation
    action_topic: salsa/action
    episode_topic: salsa/episode
    qos_reliability: reliable
    qos_depth: 1000            # deep writer history: a slow reliable reader (the monitor under load) catches up, loses nothing

/**/sim:
  ros__parameters:
    env_id: LunarLanderContinuous-v3
    env_kwargs: "{}"
    mode: lockstep
    rate_hz: 50.0              # LunarLander runs at 50 FPS
    republish_period: 0.2
    seed: 0
    max_episodes: 0
    wait_for_subscribers: 2    # start episode 0 once the monitor and the controller both hear the
                               # observations: nothing is lost to a late joiner (start the nodes in any order)
    default_action: [0.0, 0.0]
    observation_topic: salsa/observation
    action_topic: salsa/action
    reward_topic: salsa/reward
    episode_topic: salsa/episode
    qos_depth: 1000            # deep writer history: a slow reliable reader (the monitor under load) catches up, loses nothing
    fault_zero_action: ""
    fault_param_changes: ""
    fault_action_gain: [1.0, 1.0]
    fault_action_bias: [0.0, 0.0]
    fault_obs_noise_std: 0.0
    fault_episodes: ""
