# SALSA-PPO on Humanoid-v5 (MuJoCo: pip install -e .[mujoco]); 348-dim state, 17 actions.
# Networks: the paper's Humanoid row (actor = latent dynamics N and critic [400, 200, 100], encoder and
# decoder [256, 256]), h = 32 (the paper also reports 64 and 128: --latent-dim). PPO: SB3's MuJoCo
# defaults (n_steps 2048, batch 64, 10 epochs, gamma 0.99, GAE 0.95, lr 3e-4, clip 0.2) with 4 envs,
# observation normalisation inside the policy and reward scaling. The paper's budget (Isaac Gym,
# many millions of steps) does not fit this machine: BENCHMARKS.md states the steps/s measured here.
env_id: Humanoid-v5
algo: ppo
steps: 2000000
seed: 0
latent_dim: 32
actor: [400, 200, 100]
critic: [400, 200, 100]
encoder: [256, 256]
decoder: [256, 256]
ae_steps: 5000
ae_batch_size: 1024
learning_rate: 0.0003
gamma: 0.99
manifold_penalty: 0.0
spectral_penalty: 0.0
ppo:
  n_envs: 4
  n_steps: 512
  batch_size: 64
  n_epochs: 10
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  log_std_init: -1.0           # std = e^-1 x 0.4 (half the box) = 0.15
  normalize_obs: true
  normalize_reward: true
  critic_activation: tanh
eval_freq: 100000
eval_episodes: 5
final_eval_seeds: 20
checkpoint_freq: 100000
ship: final
