"""varimo.integrations: varimo crowds driven by other programs (crowd simulators).

Each integration is its own module and imports its simulator itself, so importing this package
needs nothing beyond varimo:

- ``varimo.integrations.jupedsim``: JuPedSim moves the pedestrians, a varimo ``Crowd`` animates
  them (``pip install 'varimo[sim]'``);
- ``varimo.integrations.tracks``: per-agent clips of a crowd whose agents come and go, for the
  USD and glTF writers.
"""
