"""The requests a client sends to change a node's parameters (rcl_interfaces messages)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters


def parameter_msg(name: str, value: Any) -> Parameter:
    """An rcl_interfaces Parameter for a bool, number, string or list of numbers/strings.

    Numbers in a list always go as a double array: the nodes declare their numeric lists as
    doubles, and ``[1, 2.5]`` typed by its first entry would be refused as an integer array.
    """
    v = ParameterValue()
    if isinstance(value, bool):
        v.type, v.bool_value = ParameterType.PARAMETER_BOOL, value
    elif isinstance(value, int):
        v.type, v.integer_value = ParameterType.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        v.type, v.double_value = ParameterType.PARAMETER_DOUBLE, value
    elif isinstance(value, str):
        v.type, v.string_value = ParameterType.PARAMETER_STRING, value
    elif all(isinstance(x, str) for x in value):
        v.type, v.string_array_value = ParameterType.PARAMETER_STRING_ARRAY, list(value)
    else:
        v.type = ParameterType.PARAMETER_DOUBLE_ARRAY
        v.double_array_value = [float(x) for x in value]
    return Parameter(name=name, value=v)


def set_parameters_request(values: Mapping[str, Any]) -> SetParameters.Request:
    """One SetParameters request setting ``values`` in their order."""
    request = SetParameters.Request()
    request.parameters = [parameter_msg(k, v) for k, v in values.items()]
    return request
