"""The slave daemon: the remote device.  Its logic is common.core.side.SlaveSide."""
