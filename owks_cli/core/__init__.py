"""Pure numerics: numpy in, numpy out; no files, no config, no command line."""
