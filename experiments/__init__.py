"""shadelab experiments: YAML-configured sweeps composed from :mod:`shadelib`."""
