"""Layer 5, experiments: the virtual runner (``virtual``: both sides in one process on a
simulated link, in virtual time, through the wire format), the realtime runner
(``realtime``: both daemons as processes), the merged trace (``trace``), the command
line (``cli``), the figures of merit (``metrics``), the delay study (``study``) and the
figures (``plot``)."""
