"""torch adapters: behaviour cloning, rollouts, matched-seed validation."""
