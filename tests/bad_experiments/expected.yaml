# Each broken experiment file -> the substring its one-line error must contain, and
# (where known) the line the error names: `cosim: error: <file>:<line>: ...`.
# Checked by tests/cosim/test_bad_inputs.py.
budget_long_packet_run.yaml:
  error: pass --force to run anyway
  line: 3
budget_microsecond_sampling.yaml:
  error: 'duration: needs ≈ 3.6e+09 sampling instants: ≈ 28 h wall, mostly ≈ 28 µs per instant (limit 24 h); pass --force to run anyway'
  line: 3
budget_million_nodes.yaml:
  error: 'network.topology: needs ≈ 32 TB of memory, mostly the distance matrix of 1e+06 nodes (32 bytes per node pair) (limit 16 GB); pass --force to run anyway'
  line: 15
cap_infinite_capacity.yaml:
  error: 'network.capacity: expected a finite number'
  line: 13
cap_negative_capacity.yaml:
  error: 'network.capacity: expected a data rate in bit/s > 0, got ''-2.0e6'''
  line: 13
cap_packet_too_large.yaml:
  error: 'network.packet_size: a 4000-byte packet does not fit an 802.11 frame: expected at most 2304 bytes'
  line: 14
cap_zero_capacity.yaml:
  error: 'network.capacity: expected a data rate in bit/s > 0, got 0'
  line: 13
cap_zero_packet_size.yaml:
  error: 'network.packet_size: expected a size in bytes > 0, got 0'
  line: 14
dup_loop_name.yaml:
  error: 'loops: duplicate loop name ''loop1'''
dup_node_name.yaml:
  error: 'invalid YAML: duplicate key ''n1'' (first at line 20)'
  line: 26
dup_route_flow.yaml:
  error: 'invalid YAML: duplicate key ''loop1/sensor'' (first at line 16)'
  line: 17
dup_top_level_key.yaml:
  error: 'invalid YAML: duplicate key ''duration'' (first at line 3)'
  line: 5
mac_basic_rate_zero.yaml:
  error: 'network.dcf.basic_rate: expected a data rate in bit/s > 0, got 0'
  line: 12
mac_cw_min_above_cw_max.yaml:
  error: 'network.dcf: cw_max (31) must be >= cw_min (63)'
  line: 12
mac_cw_min_negative.yaml:
  error: 'network.dcf.cw_min: expected an integer >= 1, got -1'
  line: 12
mac_maxweight_retry_negative.yaml:
  error: 'network.maxweight.retry_limit: expected an integer >= 0, got -1'
  line: 12
mac_retry_limit_huge.yaml:
  error: 'network.dcf.long_retry_limit: expected an integer <= 255, got 1000'
  line: 12
mac_retry_limit_zero.yaml:
  error: 'network.dcf.short_retry_limit: expected an integer >= 1, got 0'
  line: 12
mac_rts_threshold_negative.yaml:
  error: 'network.dcf.rts_threshold: expected a size in bytes >= 0, got -5'
  line: 12
mac_unknown_mac.yaml:
  error: 'network.mac: expected ''dcf'' or ''maxweight'', got ''csma'''
  line: 11
name_absolute_path.yaml:
  error: 'name: expected a name without ''/'''
  line: 2
name_dot_dot.yaml:
  error: 'name: expected a name, not ''..'''
  line: 2
name_loop_with_slash.yaml:
  error: 'loops.2.name: expected a name without ''/'''
  line: 29
name_path_traversal.yaml:
  error: 'name: expected a name without ''/'', backslashes or control characters, got ''../../etc'''
  line: 2
net_grid_spacing_beyond_range.yaml:
  error: 'network.topology: node ''n1'' at (0, 0) is out of range of every other node'
net_isolated_unused_node.yaml:
  error: 'network.topology: node ''n7'' at (5000, 5000) is out of range'
  line: 26
net_large_unroutable_hops.yaml:
  error: 'generate.hops: cannot place 50 loops with plant and controller 40 hop(s) apart'
net_node_out_of_range.yaml:
  error: 'network.topology: node ''n6'' at (900, 50) is out of range of every other node (tx_range 250 m)'
  line: 25
net_route_missing_link.yaml:
  error: 'network.routes.loop1/sensor: route ''n1'' -> ''n4'': no link ''n1'' -> ''n3'' (400 m apart, range 250 m)'
net_unroutable_pair.yaml:
  error: 'loops.0: no route from ''n1'' to ''n4'': they are not connected within the 250 m transmission range'
range_adaptation_start_unknown.yaml:
  error: "adaptation.start: expected 'model' or 'cold', got 'warm'"
  line: 42
range_adaptive_period_outside_bounds.yaml:
  error: 'loops.0.sampling: period 0.05 s must lie in [min_period 0.1 s, max_period 0.4 s]'
  line: 30
range_burst_longer_than_every.yaml:
  error: 'loops.1.plant.disturbance.bursts: duration (20 s) must not exceed every (15 s)'
  line: 26
range_cs_below_tx.yaml:
  error: 'network: cs_range (100 m) must be >= tx_range (250 m)'
range_event_beyond_duration.yaml:
  error: 'network.events.0.at: 200 s is not within the run (duration 180 s)'
  line: 15
range_loss_above_one.yaml:
  error: 'network.loss: expected a number < 1, got 1.5'
  line: 12
range_negative_duration.yaml:
  error: 'duration: expected a time in seconds > 0, got -20'
  line: 3
range_negative_period.yaml:
  error: 'loops.0.sampling.period: expected a time in seconds > 0, got -0.0125'
  line: 21
range_negative_update_period.yaml:
  error: 'adaptation.update_period: expected a time in seconds > 0, got -0.2'
  line: 20
range_phase_beyond_period.yaml:
  error: 'loops.0.sampling: phase 0.02 s must lie in [0, period 0.0125 s): the offset of the loop''s instants'
  line: 46
range_queue_limit_zero.yaml:
  error: 'network.queue_limit: expected an integer >= 1, got 0'
  line: 17
range_start_scale_negative.yaml:
  error: 'adaptation.start_scale: expected a number > 0, got -4'
  line: 42
range_start_scale_zero.yaml:
  error: 'adaptation.start_scale: expected a number > 0, got 0'
  line: 42
range_zero_duration.yaml:
  error: 'duration: expected a time in seconds > 0, got 0'
  line: 3
range_zero_period.yaml:
  error: 'loops.0.sampling.period: expected a time in seconds > 0, got 0'
  line: 11
range_zero_reference_period.yaml:
  error: 'reference.period: expected a time in seconds > 0, got 0'
  line: 7
ref_adaptive_needs_packet_network.yaml:
  error: 'loops.0.sampling.policy: adaptive sampling needs the prices of a packet network'
  line: 21
ref_event_down_twice.yaml:
  error: 'network.events.1.down: ''n6'' is already down at 90 s'
  line: 17
ref_event_overlapping_loss.yaml:
  error: 'network.events.1.at: this loss burst [80, 100] s overlaps network.events.0''s [60, 90] s'
  line: 17
ref_event_unknown_node.yaml:
  error: 'network.events.0.down: ''n33'' is not a node of network.topology'
  line: 15
ref_event_up_before_down.yaml:
  error: 'network.events.0.up: ''n6'' is not down at 60 s'
  line: 15
ref_missing_node.yaml:
  error: 'loops.0.controller.node: required on a packet network'
  line: 38
ref_route_unknown_flow.yaml:
  error: 'network.routes.loop9/sensor: no such flow (did you mean ''loop'
  line: 15
ref_route_unknown_node.yaml:
  error: 'network.routes.loop1/sensor: ''n33'' is not a node of network.topology'
  line: 15
ref_route_wrong_ends.yaml:
  error: 'network.routes.loop1/control: route [''n1'', ''n2'', ''n3'', ''n4''] must start at ''n4'' and end at ''n1'''
  line: 15
ref_same_node.yaml:
  error: 'loops.0: plant and controller are both on node ''n1'''
  line: 38
ref_unknown_grid_node.yaml:
  error: 'loops.2.controller.node: ''n13'' is not a node of network.topology (nodes: n1, n2,'
  line: 43
ref_unknown_node.yaml:
  error: 'loops.0.plant.node: ''n9'' is not a node of network.topology (nodes: n1, n2, n3, n4, n5, n6)'
  line: 37
syntax_alias_bomb.yaml:
  error: 'invalid YAML: more than 1e+06 values with aliases expanded'
syntax_bad_indent.yaml:
  error: 'invalid YAML: mapping values are not allowed here'
  line: 11
syntax_deep_nesting.yaml:
  error: 'invalid YAML: nested deeper than 64 levels'
syntax_empty_file.yaml:
  error: expected a mapping of experiment fields at the top level
syntax_not_a_mapping.yaml:
  error: invalid YAML
syntax_python_name.yaml:
  error: 'tag: only plain YAML data is accepted'
  line: 2
syntax_python_object.yaml:
  error: 'invalid YAML: ''tag:yaml.org,2002:python/object/apply:os.system'' tag: only plain YAML data is accepted'
  line: 4
syntax_tab_indent.yaml:
  error: 'invalid YAML: found character ''\t'' that cannot start any token'
  line: 10
syntax_two_documents.yaml:
  error: 'invalid YAML: expected a single document in the stream, but found another document'
syntax_unclosed_flow.yaml:
  error: invalid YAML
syntax_unquoted_bracket.yaml:
  error: invalid YAML
type_capacity_with_unit.yaml:
  error: 'network.capacity: expected a data rate in bit/s (a plain number, no unit), got ''2 Mbit/s'''
  line: 13
type_duration_nan.yaml:
  error: 'duration: expected a finite number'
  line: 3
type_duration_string.yaml:
  error: 'duration: expected a time in seconds (a plain number, no unit), got ''10s'''
  line: 3
type_event_two_changes.yaml:
  error: 'network.events.0: give exactly one of down, up, move, loss, capacity (got down, up)'
  line: 15
type_loops_mapping.yaml:
  error: 'loops: expected a list, got {'
  line: 8
type_packet_size_float.yaml:
  error: 'network.packet_size: expected an integer, got 260.5'
  line: 14
type_period_list.yaml:
  error: 'loops.0.sampling.period: expected a time in seconds, got [0.0125]'
  line: 21
type_position_infinite.yaml:
  error: 'network.topology.nodes.n3.0: expected a finite number'
  line: 22
type_position_scalar.yaml:
  error: 'network.topology.nodes.n2: expected a list, got 50'
  line: 21
type_seed_float.yaml:
  error: 'seed: expected an integer, got 1.5'
  line: 4
type_wave_enabled.yaml:
  error: 'loops.0.wave.enabled: expected true or false, got ''maybe'''
  line: 12
unknown_key_adaptation.yaml:
  error: 'adaptation: unknown key ''update_perod'' (did you mean ''update_period''?)'
  line: 20
unknown_key_bursts.yaml:
  error: 'loops.1.plant.disturbance.bursts: unknown key ''duraton'' (did you mean ''duration''?)'
  line: 26
unknown_key_dcf.yaml:
  error: 'network.dcf: unknown key ''cw_minn'' (did you mean ''cw_min''?)'
  line: 12
unknown_key_fixed_network.yaml:
  error: 'network: unknown key ''dealy'' (did you mean ''delay''?)'
  line: 11
unknown_key_generate.yaml:
  error: 'generate: unknown key ''stager'' (did you mean ''stagger''?)'
  line: 27
unknown_key_grid_topology.yaml:
  error: 'network.topology.grid: unknown key ''spacnig'' (did you mean ''spacing''?)'
  line: 16
unknown_key_maxweight.yaml:
  error: 'network.maxweight: unknown key ''weigths'' (did you mean ''weights''?)'
  line: 12
unknown_key_no_near_match.yaml:
  error: 'loops.0.plant: unknown key ''colour'' (expected one of: disturbance, fmi, fmu, gains, input, input_scale, interface, isolate, linearization, node, output, output_scale, output_timing, parameters, ssp, states, system)'
  line: 19
unknown_key_perod.yaml:
  error: 'loops.0.sampling: unknown key ''perod'' (did you mean ''period''?)'
  line: 21
unknown_key_top_level.yaml:
  error: '(top level): unknown key ''durration'' (did you mean ''duration''?)'
  line: 3
