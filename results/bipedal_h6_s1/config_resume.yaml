env_id: BipedalWalker-v3
env_kwargs: {}
algo: td3
steps: 1000000
seed: 1
latent_dim: 6
actor:
- 400
- 300
critic:
- 400
- 300
encoder:
- 100
- 100
decoder:
- 200
- 200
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
sac_log_std_init: -1.0
sac_saturation_margin: 1.0e-06
eval_freq: 20000
eval_episodes: 5
final_eval_seeds: 100
checkpoint_freq: 20000
ship: best
out: runs/bipedal_h6_s1
progress_bar: false
