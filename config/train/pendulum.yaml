# SALSA-TD3 on Pendulum (salsa_ros.tools.train.TrainConfig documents every field).
# Architecture: the paper's table (appendix 'Experimental and Implementation Details').
# Hyperparameters: the SB3 prototype's (gamma 0.98, buffer 200k, 10k random steps, noise 0.1, lr 1e-3),
# since the paper's 5e5-2e6 steps at lr 1e-5..1e-4 do not fit this machine.
env_id: salsa/Pendulum-v0     # Pendulum-v1 dynamics, settable g/m/l (salsa_ros.tools.envs)
env_kwargs: {}                # e.g. {g: 10.0, m: 1.0}
algo: td3                     # td3 | ddpg | sac
steps: 40000                  # actor-critic environment steps
seed: 0                       # one seed for random/numpy/torch/env/action space
latent_dim: 3                 # h
actor: [100, 100, 100]        # latent-dynamics network N(s) -> A_t (paper: actor)
critic: [100, 100, 100]       # each of TD3's two critics (paper: critic)
encoder: [40, 40]             # autoencoder encoder hidden layers (tanh output)
decoder: [100, 100]           # autoencoder decoder hidden layers
ae_steps: 10000               # autoencoder Adam steps on uniform actions (500 steps already give ~3e-6)
ae_batch_size: 1024           # autoencoder batch size
ae_lr: 0.003                  # autoencoder initial lr (cosine decay to 1e-3 of it)
min_latent_norm: 0.0          # hinge keeping ||Enc(u)|| above this (0: off)
centre_latent: false          # anchor Enc(0 torque) = 0 (then set a non-zero reset_action)
reset_action: []              # a_{-1} in env units (empty: box centre, 0 torque)
learning_rate: 0.001          # Adam lr, actor and critic
buffer_size: 200000           # replay buffer capacity
learning_starts: 10000        # uniform-random steps before learning
batch_size: 256               # minibatch size (paper: 256)
gamma: 0.98                   # discount
tau: 0.005                    # target polyak coefficient (paper: 0.001-0.005)
action_noise: 0.1             # Gaussian exploration std, normalised units
train_freq: 1                 # env steps per gradient phase
gradient_steps: 1             # gradient steps per phase
policy_delay: 2               # TD3 delayed actor update
manifold_penalty: 10.0        # lambda * ||Enc(Dec(z')) - z'||^2 (from the one-seed phase study of ab88059/890cd59,
                              # its script since removed; docs/readouts.md's variants all keep it)
spectral_penalty: 0.5         # mu * ||A_t||_F^2 (set by the one-seed phase study, a638c22; docs/readouts.md
                              # measures that it pins rho(I+A) at 1, so the shipped model uses 0: MODELS.md)
sac_log_std_init: -1.0        # SAC only: initial pre-tanh log std
eval_freq: 5000               # periodic evaluation every N steps (seeds 1000+)
eval_episodes: 10             # episodes per periodic evaluation
final_eval_seeds: 100         # final evaluation on seeds 0..99
checkpoint_freq: 10000        # SB3 checkpoint + replay buffer for --resume
ship: final                   # final | best (by periodic evaluation)
out: ""                       # run dir (default runs/<env>_<algo>_s<seed>)
progress_bar: true            # tqdm progress bar
