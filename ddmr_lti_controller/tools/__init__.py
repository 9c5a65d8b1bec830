"""Command-line tools: ``ddmr-synthesize``, ``ddmr-evaluate``, ``ddmr-demo``, ``ddmr-trigger``."""
