"""Decision layer: observability, Master/Slave roles from shared state tuples, target sharing."""
from agents.decision.roles import DecisionCounters, DecisionLayer, DecisionParams
from agents.decision.table import D_TABLE, decide
from agents.decision.targets import TargetStore, predict_target

__all__ = ["D_TABLE", "decide", "DecisionCounters", "DecisionLayer", "DecisionParams", "TargetStore", "predict_target"]
