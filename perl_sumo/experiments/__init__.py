"""Running experiments: the closed loop of one run, single runs, batches and their executors, and
the paper's Table 1 experiment."""
