# The configuration shipped until 2026-12-21, on pendulum_h3.npz (ed564bf1119a, which alternates its torque
# every step upright: issue 26), kept with its own plant, calibration and figures; config/pendulum.yaml now
# runs pendulum_prev_h3.npz. Parameters of the three salsa_ros nodes on Pendulum, keyed by node name.
#   ros2 run salsa_ros sim        --ros-args --params-file config/pendulum_h3.yaml
#   ros2 run salsa_ros controller --ros-args --params-file config/pendulum_h3.yaml
#   ros2 run salsa_ros monitor    --ros-args --params-file config/pendulum_h3.yaml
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
    # Risk detector 'danger_residual' (issue 27; docs/danger.md): the danger forecast OR the
    # command/execution mismatch. Forecast: the policy and the plant model
    # salsa_ros/models/plants/pendulum_h3_sim.npz rolled 25 steps (1.25 s) ahead, 8 members; its channel alarms
    # when more than half of them leave the safe set |theta| < 1 rad. Plant and arm rule come from the
    # own-system workflow on recordings of this sim's nominal operation (docs/danger.md "The shipped alarm"):
    #   python -m salsa_ros.tools.sim_offline salsa_ros/models/pendulum_h3.npz --env-id salsa/Pendulum-v0 \
    #       --episodes 1100 --seed 50000 --obs-noise 0.01 --out runs/pendulum_sim_nominal_1100.npz   (3.06 h)
    #   salsa-fit-plant salsa_ros/models/pendulum_h3.npz runs/pendulum_sim_nominal_1100.npz \
    #       --out salsa_ros/models/plants/pendulum_h3_sim.npz --unit-pair 0,1 --safe-set pendulum
    # The detector arms once the forecast has said p = 0 for 5 consecutive steps inside the set (the plant
    # file's "held" arm rule: 1 + the longest such run in a nominal stay that was left again), so a swing-up
    # that the forecast sees leaving never arms it. Mismatch: executed minus predicted action (exact in
    # simulation; on a robot calibrate it on the actuator feedback). Score = max(p / 0.5, residual / 1e-6);
    # the flag rises above 0.125 (config/pendulum_calibration.yaml, salsa-calibrate at 1 false alarm per hour
    # on 6.11 h of nominal recordings of this sim, seeds 80000-82199, nothing faulty seen:
    #   salsa-calibrate salsa_ros/models/pendulum_h3.npz runs/pendulum_sim_nominal_2200_s80000.npz \
    #       --rate-per-hour 1 --detector danger_residual --raise-steps 1 --clear-steps 5 \
    #       --forecast-plant salsa_ros/models/plants/pendulum_h3_sim.npz --forecast-safe-set pendulum \
    #       --out config/pendulum_calibration.yaml
    # held out: 2 onsets in 3.06 h = 0.65/h [0.08, 2.36]): the forecast channel at p > 0.0625 (one member of
    # 8 leaving), the mismatch above 1.25e-7 N m.
    # Measured (BENCHMARKS.md "The shipped alarm recalibrated"): the same episodes as the live benchmark
    # without ROS (bench/sim_danger_rates.py, seeds 60000+, sensor noise 0.01): 0 false alarms in 1100 nominal
    # episodes, 3.06 h of all operation, swing-up included (95% CI [0, 1.21] per hour; the previous plant
    # and arm rule: 14, 4.58/h); mass 1 -> 2.5 at step 100: 8 of 100 fell, all warned, median lead 0.50 s;
    # mass 3.0: 100 of 100 fell, all warned, 0.45 s; mass 1.6: 0 of 100 alarmed (the same with p > 0.5).
    # Live through the nodes: BENCHMARKS.md. Harm-aware benchmark (its own protocol and calibration; `salsa-benchmark harm`):
    # recall 1.00 before every fall of the four harmful families, leads 0.25-0.50 s with the nominal plant.
    # p > 0.5 is a level set by hand, not a calibrated rate.
    # Option (issue 27, plant b; BENCHMARKS.md "Grey-box forecast"): forecast_plant
    # salsa_ros/models/plants/pendulum_h3_iv.npz (instrumental-variables fit) with forecast_greybox_window: 40
    # (torque gain and offset identified online over 2 s): median leads 5.2 / 0.60 / 0.90 / 0.65 s on the
    # harm-aware benchmark, 1.32 nominal false alarms per hour [0.43, 3.09] there with its old arm rule.
    # The previous detector 'salsa' (config/early_warning.yaml) stays available: 243 alarm onsets per hour
    # of all nominal operation at its 0.7148, alarms on 98-100% of harmless-change episodes.
    detector: danger_residual
    calibration_file: config/pendulum_calibration.yaml
    raise_threshold: 0.125
    clear_threshold: 0.125
    raise_steps: 1
    clear_steps: 5
    forecast_plant: salsa_ros/models/plants/pendulum_h3_sim.npz
    forecast_safe_set: pendulum
    forecast_horizon: 25
    forecast_members: 8
    forecast_every: 1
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
