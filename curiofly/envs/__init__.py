"""Task environments: the motor command layer, L2FC and Hover, batched and as Gymnasium envs."""
