"""Helpers shared by several test modules: scene builders and renderers, no tests."""
