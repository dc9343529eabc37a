"""Control: the model-predictive path tracker."""
