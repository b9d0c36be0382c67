"""Bundled platform parameter files."""
