"""Bench hardware (docs/hardware.md): LeArm board + BWT901CL sensors over serial, and an emulator.

Pure protocol modules (:mod:`~flexctl.hw.learm`, :mod:`~flexctl.hw.witmotion`), the
pyserial transport (:mod:`~flexctl.hw.transport`, the only module importing pyserial),
calibration, servo models, the joint estimator, the bench strategies and loop
(:mod:`~flexctl.hw.loop`) and the pseudo-terminal emulator (:mod:`~flexctl.hw.emulator`).
"""
