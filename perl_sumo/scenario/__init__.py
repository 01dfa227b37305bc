"""The scenario: typed configuration (schema, settings), its strict loader, controller names and
the leader's reference profiles."""
