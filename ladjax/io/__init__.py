"""Real I/O for ladjax (paper §6): haptic devices, paired controllers, CAN, recording, runner.

Submodules (import them directly; optional dependencies load only with the one that needs
them, so ``import ladjax.io`` itself is free):

* :mod:`ladjax.io.falcon` - the Falcon's frame codec, delta-robot kinematics, and backends
  (FTDI hardware with *your* firmware file, a simulated unit, replay);
  :mod:`ladjax.io.joystick` - a gamepad as a force-less device (pygame);
* :mod:`ladjax.io.haptics` - the paired PD controllers of eq. 9 / Table 2, the mode switch,
  limited control, the grip-to-command map;
* :mod:`ladjax.io.can` - the chair's DBC frames, the host link and its watchdog, a simulated
  chair (python-can, cantools);
* recordings (mcap): :mod:`ladjax.io.mcap_write` - MCAP recording;
  :mod:`ladjax.io.mcap_read` - reading it back, also cut-short or damaged files;
  :mod:`ladjax.io.compile` - a recording as demonstration arrays;
  :mod:`ladjax.io.importers` - CAN-log and ROS-bag import; :mod:`ladjax.io.replay` - bitwise
  replay; :mod:`ladjax.io.record` re-exports all of them;
* :mod:`ladjax.io.runner` - the real-time loops around the LAD step (learning while the
  demonstrator demonstrates, assisting after); :mod:`ladjax.io.realtime` - thread priorities,
  the garbage-collector monitor, latency statistics, the step's warm-up;
  :mod:`ladjax.io.lad_model` - the LAD model a session runs and its config as JSON;
  :mod:`ladjax.io.session` - a whole simulated session (or a hardware one);
* :mod:`ladjax.io.clock` - wall and manual clocks (every timeout takes an injected clock).
"""
