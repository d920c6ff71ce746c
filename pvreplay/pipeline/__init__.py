"""The paper's algorithms as pure functions and small classes; imports no ``io`` and no ``cli``."""
