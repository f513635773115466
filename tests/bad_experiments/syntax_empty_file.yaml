# broken on purpose (syntax_empty_file): derived from experiments/one_loop_ideal.yaml
