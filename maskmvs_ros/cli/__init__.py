"""The ``maskmvs`` command line: one module per subcommand."""
