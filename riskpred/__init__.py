"""riskpred: risk-aware trajectory prediction (Thuremella, Ince, Kunze) on Trajectron++."""
__version__ = "0.1.0"
