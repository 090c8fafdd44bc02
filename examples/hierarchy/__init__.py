"""Where hyperbolic geometry wins: tree embeddings and node classification on hierarchies."""
