"""Running experiments: the closed loop of one run (``runner``, the ``loop`` object and each
platoon's control, ``platoon_control``), single runs, batches and their executors, and the
paper's Table 1 experiment."""
