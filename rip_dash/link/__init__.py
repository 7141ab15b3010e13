"""The rig link: the serial protocol between rip_dash and a rig (docs/protocol.md)."""
