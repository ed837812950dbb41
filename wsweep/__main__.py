from wsweep.cli import entry

entry()
