"""The flight stacks, one module each: a module that declares ``DIALECT`` (a :class:`gcs.fly.dialect.Dialect`)
is found by :func:`gcs.fly.dialect.dialects`; nothing else lists them."""
