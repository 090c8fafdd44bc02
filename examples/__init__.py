"""Examples built on hypergeo's public API."""
