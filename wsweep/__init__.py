"""wsweep: the command line and the pieces the coordinator and workers share."""
