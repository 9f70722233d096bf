# A smoke-scale grid this shared machine affords (BENCHMARKS.md, "salsa-sweep"): SALSA-PPO on Pendulum,
# h = 3 and 8, 2 seeds, 10k steps each (far from converged). The paper's ablation: latent_ablation.yaml.
name: pendulum_latent_small
out: runs/sweeps/pendulum_latent_small
seeds: [0, 1]
envs:
  pendulum_ppo: config/train/pendulum_ppo.yaml
variants:
  h3: {latent_dim: 3}
  h8: {latent_dim: 8}
overrides: {steps: 10000, final_eval_seeds: 20}
cpus_per_run: 1
