"""failbench's built-in plugins. Each subpackage registers through the ``failbench`` entry-point group,
exactly as a third-party package would (see ``harness.plugins``)."""
