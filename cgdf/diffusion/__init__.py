"""Diffusion on grasp poses: the denoising loss and the annealed Langevin samplers."""
