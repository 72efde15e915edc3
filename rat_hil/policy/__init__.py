"""Policies at run time and their C: the ONNX runtime policy and its interface (runtime,
onnx_interface), the open-loop gait, the states a policy is checked on, and the C generator
(to_c; its parts c_graph, c_header, c_source, c_literals). The exporter and the C ≡ ONNX parity
check are in rat_hil.training (they need the learner's model)."""
