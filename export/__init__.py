"""Policy export tools (import export), on top of rat_hil: the Cortex-M footprint of a policy,
terrain fill and on-board vectors. The exporters themselves live in rat_hil
(rat_hil.training.export, rat_hil.training.to_onnx, rat_hil.training.parity, rat_hil.policy.to_c)
so that rat_hil never imports export (docs/design-notes.md, "Where the exporters live")."""
