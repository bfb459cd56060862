from tests.support.torch_threads import one_torch_thread  # noqa: F401  (autouse fixture)
