"""Policy export (import export): torch -> ONNX with its contract, ONNX -> C for the MCU,
and the numeric parity checks between torch, onnxruntime and the generated C."""
