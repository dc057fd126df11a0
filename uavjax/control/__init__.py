"""Flight stack (velocity -> attitude -> rate -> mixer) and the PD image-plane tracker."""
