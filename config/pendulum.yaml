# Parameters of the three salsa_ros nodes on Pendulum, keyed by node name.
#   ros2 run salsa_ros sim        --ros-args --params-file config/pendulum.yaml
#   ros2 run salsa_ros controller --ros-args --params-file config/pendulum.yaml
#   ros2 run salsa_ros monitor    --ros-args --params-file config/pendulum.yaml
# model_file is relative to the working directory; give an absolute path (or
# -p model_file:=...) when running from elsewhere.
/**/monitor:
  ros__parameters:
    model_file: salsa_ros/models/pendulum_prev_h3.npz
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
    # salsa_ros/models/plants/pendulum_prev_h3_iv.npz rolled 25 steps (1.25 s) ahead, 8 members, its torque gain
    # and offset identified online over the last 40 steps (the grey-box correction, used only once its window lies
    # in the safe set and it explains half the window's one-step error; docs/danger.md "Grey-box correction");
    # its channel alarms when members leave the safe set |theta| < 1 rad. Plant, arm rule and level come from the
    # own-system workflow on recordings of this sim's nominal operation with this model (docs/danger.md):
    #   python -m salsa_ros.tools.sim_offline salsa_ros/models/pendulum_prev_h3.npz --env-id salsa/Pendulum-v0 \
    #       --episodes 1100 --seed 50000 --obs-noise 0.01 --out runs/prev/nominal_1100_s50000.npz   (3.06 h)
    #   salsa-fit-plant salsa_ros/models/pendulum_prev_h3.npz runs/prev/nominal_1100_s50000.npz --fit iv \
    #       --out salsa_ros/models/plants/pendulum_prev_h3_iv.npz --unit-pair 0,1 --safe-set pendulum
    # (instrumental variables: the least-squares fit's action response is attenuated by the sensor noise, and a
    # gain identified on it cannot correct the forecast; docs/danger.md). The detector arms once the forecast has
    # said p = 0 for 3 consecutive steps inside the set (the plant file's "held" arm rule: 1 + the longest such
    # run in a nominal stay that was left again), so a swing-up that the forecast sees leaving never arms it.
    # Mismatch: executed minus predicted action (exact in simulation; on a robot calibrate it on the actuator
    # feedback). Score = max(p / 0.5, residual / 1e-6); the flag rises above 0.375
    # (config/pendulum_prev_h3_greybox_calibration.yaml, salsa-calibrate at 0.5 false alarms per hour, half the
    # target, on 12.5 h of further nominal recordings, seeds 80000-84499, nothing faulty seen:
    #   python -m salsa_ros.tools.sim_offline salsa_ros/models/pendulum_prev_h3.npz --env-id salsa/Pendulum-v0 \
    #       --episodes 4500 --seed 80000 --obs-noise 0.01 --out runs/prev/nominal_4500_s80000.npz
    #   salsa-calibrate salsa_ros/models/pendulum_prev_h3.npz runs/prev/nominal_4500_s80000.npz \
    #       --rate-per-hour 0.5 --detector danger_residual --raise-steps 1 --clear-steps 5 \
    #       --forecast-plant salsa_ros/models/plants/pendulum_prev_h3_iv.npz --forecast-safe-set pendulum \
    #       --forecast-greybox-window 40 --forecast-hold-window 20 --out runs/gate/calibration_0.5.yaml  (copied)
    # held out: 0 onsets in 6.25 h [0.00, 0.59]/h; calibration half 1 in 6.25 h): the forecast channel at
    # p > 0.1875 (2 members of 8 leaving), the mismatch above 3.75e-7 N m.
    # Measured (BENCHMARKS.md "The grey-box forecast shipped"): through the three nodes on 1500 nominal episodes
    # (seeds 70000+, 90000+, 95000+; 4.17 h of all operation, swing-up included, every observation evaluated):
    # 0 false alarms, 95% CI [0, 0.89] per hour; mass 1 -> 2.5 at step 100: 1 of 30 fell, warned 0.80 s ahead,
    # 2 of the 29 that held alarmed; mass 1.6: 0 of 30 alarmed. Harm-aware benchmark with this file's own alarm
    # (`salsa-benchmark harm --params config/pendulum.yaml`, bench/results/harm_benchmark.md): recall 1.00 before
    # every fall of the four harmful families, leads 5.28 s (actuator gain ramp, the mismatch channel), 0.50 s
    # (angle bias), 0.70 s (mass 2.5), 0.80 s (freeze 4 of 5), the last three the forecast's; 0 of 240
    # harmless-change episodes alarmed; 0 nominal alarms in 1.11 h. The forecast adds about 2.9 ms of CPU per
    # observation (5.8% of the 50 ms period).
    # The previous alarm of this model (the least-squares plant, no grey-box, level 0.5: 0.35 s before the
    # angle-bias falls, 0.45 s before the mass-2.5 falls): forecast_plant pendulum_prev_h3_sim.npz,
    # forecast_greybox_window 0, calibration_file config/pendulum_prev_h3_calibration.yaml, raise/clear 0.5.
    # The previous shipped configuration (pendulum_h3.npz, which alternates its torque every step upright):
    # config/pendulum_h3.yaml, with its own plant, calibration and figures. The detector 'salsa'
    # (config/early_warning.yaml) is calibrated for pendulum_h3.npz only: this model refuses it at start.
    detector: danger_residual
    calibration_file: config/pendulum_prev_h3_greybox_calibration.yaml
    raise_threshold: 0.375
    clear_threshold: 0.375
    raise_steps: 1
    clear_steps: 5
    forecast_plant: salsa_ros/models/plants/pendulum_prev_h3_iv.npz
    forecast_safe_set: pendulum
    forecast_horizon: 25
    forecast_members: 8
    forecast_every: 1
    forecast_greybox_window: 40
    # Held sensor readings (docs/danger.md; 2026-12-21): a reading that repeats the last one bit for bit is held,
    # so the forecast rolls the plant from the dead-reckoned state and its policy reads held values on the last
    # 20 steps' refresh pattern. Nominal readings never repeat (sensor noise), so the forecast, the calibration
    # above and every nominal figure are those without it, to the bit; on the harm-aware benchmark's sensor
    # families it lengthens the warnings (freeze 4 of 5: 0.70 -> 0.95 s; random holds at 0.8: recall 0.57 -> 1.00)
    # and alarms on none of the six sensor families no episode fell in (BENCHMARKS.md "Held sensor readings").
    forecast_hold_window: 20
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
    model_file: salsa_ros/models/pendulum_prev_h3.npz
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
    fault_obs_hold: ""         # e.g. "4/5@100": from step 100 the reading is held (repeated bit for bit) 4 steps of every 5
    fault_episodes: ""         # e.g. "1, 3"; "" for every episode
