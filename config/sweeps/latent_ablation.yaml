# The paper's latent-size ablation (its results table: h = 3, 4, 6, 8, 16) with SALSA-PPO on Pendulum and
# SALSA-TD3 on LunarLanderContinuous, 3 training seeds; every run is a salsa-train run (provenance in its
# model.npz). salsa-sweep config/sweeps/latent_ablation.yaml [--address ...]
name: latent_ablation
out: runs/sweeps/latent_ablation
seeds: [0, 1, 2]
envs:
  pendulum_ppo: config/train/pendulum_ppo.yaml
  lunarlander_td3: config/train/lunarlander.yaml
variants:
  h3: {latent_dim: 3}
  h4: {latent_dim: 4}
  h6: {latent_dim: 6}
  h8: {latent_dim: 8}
  h16: {latent_dim: 16}
overrides: {}
cpus_per_run: 1
