"""The `skyservo` command line: `skyservo.py` is the entry point, one module per command group. The parser,
number types and errors every command and measurement tool shares are `deploy/args.py`, below both."""
