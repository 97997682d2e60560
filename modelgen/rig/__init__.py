"""The rig layer: firmware I/O, processor-in-the-loop on simavr (docs/pil.md)."""
