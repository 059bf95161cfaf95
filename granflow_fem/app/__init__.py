"""Layer 7, app: the ``granflow`` command, one module per subcommand; each parses its options,
calls the library and prints.  Imports every layer below; nothing imports it."""
