"""Policies at run time and their export: the ONNX runtime policy and its interface (runtime,
onnx_interface), the open-loop gait, the states a policy is checked on, the exporter with its
contract (export), the C generator (to_c) and the C ≡ ONNX parity check (parity)."""
