from vmeter.cli import entry

entry()
