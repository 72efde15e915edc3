"""The method's core, with no physics, no link and no learning library: the configuration and
its constants (config), the time cluster (cluster), the reward, the history ring, the policy
contract, run provenance and the optional extras' messages. Every other package may import
core; core imports none of them (and no mujoco, gymnasium or torch)."""
