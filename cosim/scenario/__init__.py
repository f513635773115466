"""The experiment: its schema, YAML reading and --set overrides, error locations, semantic checks, the budget."""
