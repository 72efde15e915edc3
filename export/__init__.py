"""Policy export tools (import export), on top of rat_hil: the Cortex-M footprint of a policy,
terrain fill and on-board vectors. The exporters themselves live in rat_hil.policy
(rat_hil.policy.export, rat_hil.policy.to_c, rat_hil.policy.parity) and rat_hil.training.to_onnx,
so that rat_hil never imports export (docs/design-notes.md, "Where the exporters live")."""
