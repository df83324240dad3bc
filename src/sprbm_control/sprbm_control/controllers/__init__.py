"""One file per controller; sprbm_control.registry imports every module here, and each registers
its controllers by name (docs/controllers.md)."""
