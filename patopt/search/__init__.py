"""Search adapters: pattern spaces and objectives from configs, optuna studies."""
