"""Plain-C FMUs that stand in for third-party components in the tests; built by
:func:`cbuild.build_c_fmus`."""
