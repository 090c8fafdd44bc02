"""DHANet example: hand-object reconstruction with hyperbolic graph layers."""
