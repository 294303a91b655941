"""The learning loop on a robot, safely: robot interface, wire protocol, safety layer, emulator,
trial logs (Sec. IV-A1, III-D, V-B). See ``hardware/README.md``; nothing here is imported by ``eed``
unless a robot is used."""
