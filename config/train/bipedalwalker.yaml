# SALSA-TD3 on BipedalWalker-v3 (the paper's reward table; salsa_ros.tools.train.TrainConfig documents every field).
# Architecture: the paper's BipedalWalker row (actor/critic [400, 300], encoder [100, 100], decoder [200, 200],
# h >= 4: the paper reports that h = 3 fails). Hyperparameters: RL Zoo TD3 BipedalWalker-v3
# (gamma 0.98, buffer 200k, 10k random steps, normal noise 0.1, lr 1e-3, 1e6 steps).
env_id: BipedalWalker-v3
env_kwargs: {}
algo: td3                     # td3 | ddpg | sac
steps: 1000000                # actor-critic environment steps (RL Zoo TD3: 1e6); resume with --resume --steps N
seed: 0                       # one seed for random/numpy/torch/env/action space
latent_dim: 4                 # h (the paper's table: 280.9 at h = 4)
actor: [400, 300]             # latent-dynamics network N(s) -> A_t (paper: actor)
critic: [400, 300]            # each critic (paper: critic)
encoder: [100, 100]           # autoencoder encoder hidden layers (tanh output)
decoder: [200, 200]           # autoencoder decoder hidden layers
ae_steps: 10000               # autoencoder Adam steps on uniform actions
ae_batch_size: 1024           # autoencoder batch size
ae_lr: 0.003                  # autoencoder initial lr (cosine decay to 1e-3 of it)
min_latent_norm: 0.0          # hinge keeping ||Enc(u)|| above this (0: off)
centre_latent: false          # anchor Enc(0 torque) = 0 (then set a non-zero reset_action)
reset_action: []              # a_{-1} in env units (empty: box centre, 0 torque)
learning_rate: 0.001          # Adam lr, actor and critic
buffer_size: 200000           # replay buffer capacity
learning_starts: 10000        # uniform-random steps before learning
batch_size: 256               # minibatch size
gamma: 0.98                   # discount (RL Zoo TD3 BipedalWalker-v3)
tau: 0.005                    # target polyak coefficient
action_noise: 0.1             # Gaussian exploration std, normalised units
train_freq: 1                 # env steps per gradient phase
gradient_steps: 1             # gradient steps per phase
policy_delay: 2               # TD3 delayed actor update
manifold_penalty: 10.0        # lambda * ||Enc(Dec(z')) - z'||^2
spectral_penalty: 0.0         # mu * ||A_t||_F^2 (0: pins rho(I+A) to 1, docs/readouts.md)
sac_log_std_init: -1.0        # SAC only: initial pre-tanh log std
eval_freq: 20000              # periodic evaluation every N steps (seeds 1000+)
eval_episodes: 5              # episodes per periodic evaluation (up to 1600 steps each)
final_eval_seeds: 100         # final evaluation on seeds 0..99
checkpoint_freq: 20000        # SB3 checkpoint + replay buffer for --resume
ship: best                    # the best periodic evaluation (seeds 1000+, disjoint from the reported 0-99)
out: ""                       # run dir (default runs/<env>_<algo>_s<seed>)
progress_bar: true            # tqdm progress bar
