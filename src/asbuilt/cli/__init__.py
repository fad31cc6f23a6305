"""The ``asbuilt`` command line: a thin shell over :mod:`asbuilt.pipelines` (see ``app.py``)."""
