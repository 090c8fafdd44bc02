"""Synthetic point clouds of five primitive shapes (the examples' shared toy data)."""

import math

import torch

SHAPES = ("sphere", "cube", "cylinder", "cone", "torus")


def sample(n: int, points: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` clouds of ``points`` points ``(n, points, 3)`` and their labels ``(n,)``: a random
    shape each, randomly rotated, stretched by up to 30% per axis, with noise 0.03."""
    labels = torch.randint(len(SHAPES), (n,), generator=g)
    u, v = 2 * math.pi * torch.rand(2, n, points, 1, generator=g)
    ring, z = torch.cat([u.cos(), u.sin()], -1), v / math.pi - 1
    cube = torch.rand(n, points, 3, generator=g) * 2 - 1
    side = torch.sign(torch.randn(n, points, 1, generator=g))
    cube.scatter_(-1, torch.randint(3, (n, points, 1), generator=g), side)
    sphere, cylinder = torch.cat([ring * (1 - z**2).sqrt(), z], -1), torch.cat([ring, z], -1)
    cone = torch.cat([ring * (1 - z) / 2, z], -1)
    torus = torch.cat([ring * (1 + 0.4 * v.cos()), 0.4 * v.sin()], -1)
    x = torch.stack([sphere, cube, cylinder, cone, torus], 1)[torch.arange(n), labels]
    rot = torch.linalg.qr(torch.randn(n, 3, 3, generator=g)).Q  # random rotation, stretch, noise
    x = (x * (1 + 0.3 * torch.rand(n, 1, 3, generator=g))) @ rot
    return x + 0.03 * torch.randn(x.shape, generator=g), labels
