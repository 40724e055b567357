"""The rig: command line, station configuration, plan runner, results and the Rerun recording."""
