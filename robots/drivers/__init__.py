"""Real-robot drivers (`--backend NAME`); each imports its SDK only when selected."""
