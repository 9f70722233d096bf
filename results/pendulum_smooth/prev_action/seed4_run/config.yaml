env_id: salsa/Pendulum-v0
env_kwargs:
  randomize:
    g:
    - 9.0
    - 13.0
    m:
    - 0.8
    - 1.5
algo: td3
steps: 40000
seed: 4
latent_dim: 3
actor:
- 100
- 100
- 100
critic:
- 100
- 100
- 100
encoder:
- 40
- 40
decoder:
- 100
- 100
ae_steps: 10000
ae_batch_size: 1024
ae_lr: 0.003
min_latent_norm: 0.0
centre_latent: false
reset_action: []
learning_rate: 0.001
buffer_size: 200000
learning_starts: 10000
batch_size: 256
gamma: 0.98
tau: 0.005
action_noise: 0.1
train_freq: 1
gradient_steps: 1
policy_delay: 2
manifold_penalty: 10.0
spectral_penalty: 0.0
free_penalty: 0.0
ppo: {}
dynamics_uses_prev_action: true
smooth_temporal: 0.0
smooth_spatial: 0.0
smooth_sigma: 0.05
smooth_latent_step: 0.0
sac_log_std_init: -1.0
sac_saturation_margin: 1.0e-06
eval_freq: 5000
eval_episodes: 10
final_eval_seeds: 100
checkpoint_freq: 10000
ship: final
out: runs/pend_prev_s4
progress_bar: false
