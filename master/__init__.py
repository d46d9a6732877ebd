"""The master daemon: the operator's device.  Its logic is common.core.side.MasterSide."""
