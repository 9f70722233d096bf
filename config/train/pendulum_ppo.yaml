# SALSA-PPO on Pendulum (salsa_ros.tools.train.TrainConfig and salsa_ros.tools.sb3_salsa_ppo.PPOConfig document
# every field). PPO settings: RL Zoo hyperparams/ppo.yml, Pendulum-v1 (n_envs 4, n_steps 1024, gamma 0.9,
# gae_lambda 0.95, 10 epochs, lr 1e-3, clip 0.2, 1e5 steps) without gSDE (a state-independent log std:
# sb3_salsa_ppo's docstring says why). Networks: the paper's Pendulum actor and autoencoder; the value
# network is SB3 PPO's default [64, 64] tanh, the same as the plain-PPO baseline's.
env_id: salsa/Pendulum-v0
algo: ppo
steps: 100000
seed: 0
latent_dim: 3
actor: [100, 100, 100]        # latent-dynamics network N(s) -> A_t
critic: [64, 64]              # value network (ppo.critic_activation)
encoder: [40, 40]
decoder: [100, 100]
ae_steps: 10000
learning_rate: 0.001
gamma: 0.9
manifold_penalty: 0.0
spectral_penalty: 0.0
ppo:
  n_envs: 4
  n_steps: 1024
  batch_size: 64
  n_epochs: 10
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  log_std_init: 0.0
  normalize_obs: false
  normalize_reward: false
  critic_activation: tanh
eval_freq: 10000              # a multiple of n_envs
eval_episodes: 10
final_eval_seeds: 100
checkpoint_freq: 20000
ship: final
