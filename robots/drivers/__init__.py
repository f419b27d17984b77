"""Real-robot drivers behind `--backend NAME`; each imports its SDK only when selected."""
