"""What a run leaves: trace writing and reading, report, compare, replay, live view, the recorded network."""
