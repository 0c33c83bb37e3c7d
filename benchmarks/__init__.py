"""fpte's benchmarks beyond `fpte bench`: run ``python -m benchmarks`` to list them."""
