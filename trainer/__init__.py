"""WindSAR trainer: the paper's PPO-LSTM network on rsl-rl (model.py), frozen configs (config.py), the 4-phase
curriculum (curriculum.py), the training loop and CLI (runner.py, train.py, main.py), evaluation (evaluate.py) and
plots (plots.py). Imports sim_server and protocol only; the wind server runs as a subprocess (wind_process.py)."""
