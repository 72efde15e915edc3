"""The `rat-hil` command: one module per verb (lerobot style), imported lazily."""
