"""The `ntv` command line: one thin module per verb over the other packages' libraries."""
