"""A run's record, below both ``experiments`` (which writes it) and ``analysis`` (which reads it):
the status vocabulary (:mod:`~perl_sumo.records.status`), the keys of ``record.json``
(:mod:`~perl_sumo.records.schema`), its one writer and one reader
(:mod:`~perl_sumo.records.files`) and the one builder of summary tables
(:mod:`~perl_sumo.records.summary`). It imports nothing of ``experiments`` or ``analysis``."""
