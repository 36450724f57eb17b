"""heli_sil: the ``heli-sil`` command and the public Python API, above every layer of the testbed."""
