"""Checks of the package as a whole: style, layers, dependencies, builds, installs."""
