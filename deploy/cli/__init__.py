"""The `skyservo` command line: `skyservo.py` is the entry point, one module per command group, `args.py`
the parser, number types and errors every command and measurement tool shares."""
