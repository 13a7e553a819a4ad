"""Diffusion guidance behind one interface: `none` (physics only) and `mosds`.

Use `pipeline.guidance.registry.make_guidance(name, options.guidance)`.
"""
