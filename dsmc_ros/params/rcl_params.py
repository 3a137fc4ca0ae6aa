"""ROS 2 params YAML read the way rcl reads it, and the sections rclpy applies to a node.

rcl (rcl_yaml_param_parser, Jazzy) and PyYAML disagree on plain scalars: rcl reads ``1e-4``
as a double and ``y`` / ``on`` as booleans, ``0x10`` as an integer, and everything else that is
no bool, integer or double as a string; a quoted scalar is always a string. It also refuses
what PyYAML accepts: aliases, lists that mix types (``[0, 0.5]``: an integer and a double),
nested lists, empty values, a value where a node name is expected. So the offline tools read
a params file with these rules (PyYAML only tokenizes), and a file they accept is one the
nodes accept with the same values.

Structure, as rcl has it:

- every key above ``ros__parameters`` is a part of the node name: ``arm: {dsmc_plant:
  {ros__parameters: ...}}`` is the section ``arm/dsmc_plant``;
- a mapping inside ``ros__parameters`` is a parameter namespace: ``a: {b: 1}`` sets ``a.b``;
- sections are kept in the order their names first appear, over every file and ``-p``
  override of a command line, and a later value of the same section and name replaces the
  earlier one (`ParameterSet`).

rclpy (7.1.6, ``_populate_node_parameters_from_rcl_params``) applies to a node every section
whose name, with a leading '/' added, matches the node's fully qualified name, where ``/*``
stands for one name token and ``/**`` for any number of them; sections are applied in the
order above, so a later section wins (`ParameterSet.effective`).

A file is read with `dsmc_ros.params.input_file` (a regular file of at most 256 KiB, nesting
and size within bounds) and parsed once per process: `read_params_file` keeps what it parsed
(or refused) under the path and the text, so the many checks of one run (dsmc_bringup checks
the file itself and each child's command line) read it but do not parse it again.

No rclpy here.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
import math
from pathlib import Path
import re
from typing import Any, Final

import yaml

from .input_file import (
    InputFileError, LimitedComposer, read_input_file, shown_path, YamlLimitError)

PARAMS_KEY: Final = 'ros__parameters'
WILDCARD_SECTION: Final = '/**'
"""The section a ``-p name:=value`` without a node prefix goes to (rcl's default)."""

_TRUE: Final = frozenset({'Y', 'y', 'yes', 'Yes', 'YES', 'true', 'True', 'TRUE', 'on', 'On',
                          'ON'})
_FALSE: Final = frozenset({'N', 'n', 'no', 'No', 'NO', 'false', 'False', 'FALSE', 'off', 'Off',
                           'OFF'})
_SPECIAL_FLOATS: Final = {
    '.nan': math.nan, '.NaN': math.nan, '.NAN': math.nan,
    '.inf': math.inf, '.Inf': math.inf, '.INF': math.inf,
    '+.inf': math.inf, '+.Inf': math.inf, '+.INF': math.inf,
    '-.inf': -math.inf, '-.Inf': -math.inf, '-.INF': -math.inf,
}
# What strtol(value, &end, 0) reads completely (C locale): decimal, 0x hex, 0 octal.
_INTEGER: Final = re.compile(r'[ \t\n\v\f\r]*[+-]?(?:0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)')
# What strtod reads completely: decimal with optional exponent, hex floats, inf, nan.
_DECIMAL: Final = re.compile(
    r'[ \t\n\v\f\r]*[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?')
_HEX_FLOAT: Final = re.compile(
    r'[ \t\n\v\f\r]*[+-]?0[xX](?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)(?:[pP][+-]?[0-9]+)?')
_INF_NAN: Final = re.compile(
    r'[ \t\n\v\f\r]*[+-]?(?:inf(?:inity)?|nan(?:\([0-9A-Za-z_]*\))?)', re.IGNORECASE)
_INT64: Final = (-2 ** 63, 2 ** 63 - 1)
_INT64_DIGITS: Final = 22
"""More significant digits than this (octal has the most: 22) are beyond int64 in any base."""
_PARSED_FILES_KEPT: Final = 8
"""Parsed params files `read_params_file` keeps (a run reads one or two)."""
_NAME_TOKEN: Final = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')
_WORD: Final = '[A-Za-z0-9_]'


_PLAIN_TAG: Final = '!dsmc-plain'
_STR_TAG: Final = 'tag:yaml.org,2002:str'


class ConfigError(ValueError):
    """A params file, override or parameter value that cannot be used; the message is one line."""


class _AliasFound(Exception):
    """An alias, which rcl refuses: its anchor and 1-based line."""

    def __init__(self, anchor: str, line: int) -> None:
        super().__init__(anchor)
        self.anchor = anchor
        self.line = line


class _Loader(LimitedComposer, yaml.SafeLoader):
    """PyYAML's safe tokenizer and composer; plain scalars keep the marker tag `_PLAIN_TAG`.

    rcl types a scalar itself (`rcl_scalar`) and honours one explicit tag, ``!!str``; the
    marker tells an untagged plain scalar from one tagged ``!!str``. Aliases, which rcl
    refuses, stop the composer (`_AliasFound`); so do the limits of `LimitedComposer`.
    """

    def resolve(self, kind: type, value: Any, implicit: Any) -> str:
        """Return the marker for an untagged plain scalar, else what PyYAML resolves."""
        if kind is yaml.ScalarNode and implicit[0]:
            return _PLAIN_TAG
        return super().resolve(kind, value, implicit)

    def compose_node(self, parent: Any, index: Any) -> Any:
        """Compose a node as PyYAML does; an alias is refused where it is."""
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise _AliasFound(event.anchor, event.start_mark.line + 1)
        return super().compose_node(parent, index)


def _compose(text: str, where: str) -> list[Any]:
    """Return the documents of `text` composed as rcl reads them.

    Raises:
        ConfigError: ``<where>:<line>: ...`` for an alias or a document beyond the limits.
        yaml.YAMLError: Not YAML.
    """
    try:
        return list(yaml.compose_all(text, Loader=_Loader))
    except _AliasFound as alias:
        raise ConfigError(f'{where}:{alias.line}: rcl does not support YAML aliases '
                          f'(*{alias.anchor})') from None
    except YamlLimitError as error:
        raise ConfigError(f'{where}:{error.line}: {error}') from None


@dataclass(frozen=True)
class Assignment:
    """One parameter value and where it was given.

    Attributes:
        value: bool, int, float, str or a list of one of them (rcl's types).
        origin: Where it was given, for messages: ``FILE:LINE`` or ``-p NAME:=VALUE``.
    """

    value: Any
    origin: str


@dataclass
class ParameterSet:
    """Sections of parameters in rcl's order: {section name: {parameter name: Assignment}}.

    Section names are kept as written (``dsmc_plant``, ``/dsmc_plant``, ``/**``), as rcl keeps
    them; `first_origin` says where each section first appeared.
    """

    sections: dict[str, dict[str, Assignment]] = field(default_factory=dict)
    first_origin: dict[str, str] = field(default_factory=dict)

    def section(self, name: str, origin: str) -> dict[str, Assignment]:
        """Return the section `name`, appended (first seen at `origin`) if it is new."""
        if name not in self.sections:
            self.sections[name] = {}
            self.first_origin[name] = origin
        return self.sections[name]

    def merge_into(self, into: ParameterSet) -> ParameterSet:
        """Add these sections to `into` (later values win), as if read into it; return it."""
        for name, parameters in self.sections.items():
            section = into.section(name, self.first_origin[name])
            for parameter, assignment in parameters.items():
                value = assignment.value
                section[parameter] = Assignment(
                    list(value) if isinstance(value, list) else value, assignment.origin)
        return into

    def matching(self, fully_qualified_name: str) -> Iterator[tuple[str, dict[str, Assignment]]]:
        """Yield (section name, parameters) of the sections rclpy applies to the node, in order."""
        for name, parameters in self.sections.items():
            if section_matches(name, fully_qualified_name):
                yield name, parameters

    def effective(self, fully_qualified_name: str) -> dict[str, tuple[Assignment, str]]:
        """Return {parameter: (assignment, section name)} as rclpy sees them for the node."""
        result: dict[str, tuple[Assignment, str]] = {}
        for section, parameters in self.matching(fully_qualified_name):
            for name, assignment in parameters.items():
                result[name] = (assignment, section)
        return result


def section_matches(section: str, fully_qualified_name: str) -> bool:
    """Return True if rclpy applies the section `section` to the node `fully_qualified_name`.

    As rclpy does it: '/' is put in front if missing, every ``/*`` becomes the regular
    expression ``(/WORD+)`` with WORD = [A-Za-z0-9_] (so ``/**`` becomes ``(/WORD+)*``), and
    the result must match the
    whole name. Section names hold only name characters, '/' and '*' (`read_params_file`
    refuses others), so nothing else in them is special in a regular expression.
    """
    absolute = section if section.startswith('/') else '/' + section
    pattern = absolute.replace('/*', f'(/{_WORD}+)')
    try:
        return re.fullmatch(pattern, fully_qualified_name) is not None
    except re.error:
        return False


def is_wildcard(section: str) -> bool:
    """Return True for a section that names more than one node (``/**``, ``*``, ``/ns/*``)."""
    return '*' in section


def rcl_scalar(text: str, quoted: bool) -> bool | int | float | str:
    """Return the value rcl reads from a scalar: bool, int64, double or string.

    Args:
        text: The scalar as written (without quotes).
        quoted: True for a single- or double-quoted scalar (always a string).
    """
    if quoted:
        return text
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    if _INTEGER.fullmatch(text):
        stripped = text.strip()
        sign = -1 if stripped.startswith('-') else 1
        digits = stripped.lstrip('+-')
        significant = digits[2:] if digits[:2] in ('0x', '0X') else digits
        if len(significant.lstrip('0')) > _INT64_DIGITS:
            # beyond int64 (and beyond what int() converts: 4,300 digits), as strtol's ERANGE
            return _strtod_or_string(text)
        if digits[:2] in ('0x', '0X'):
            number = int(digits[2:], 16)
        elif len(digits) > 1 and digits.startswith('0'):
            number = int(digits[1:], 8)
        else:
            number = int(digits)
        number *= sign
        if _INT64[0] <= number <= _INT64[1]:
            return number
        # strtol sets ERANGE; rcl then tries strtod, which reads decimal digits (not 0x).
    return _strtod_or_string(text)


def _strtod_or_string(text: str) -> float | str:
    """Return what rcl reads from a plain scalar that is no bool or int64: double, or string."""
    if text in _SPECIAL_FLOATS:
        return _SPECIAL_FLOATS[text]
    number = _strtod(text)
    return text if number is None else number


def _strtod(text: str) -> float | None:
    """Return what strtod reads from all of `text`, or None (not a double, or ERANGE)."""
    if _INF_NAN.fullmatch(text):
        return float(text.strip().split('(')[0])
    if _HEX_FLOAT.fullmatch(text):
        stripped = text.strip()
        negative = stripped.startswith('-')
        try:
            value = float.fromhex(stripped.lstrip('+-'))
        except OverflowError:
            return None  # ERANGE
        mantissa = re.sub(r'[pP].*', '', stripped.lstrip('+-')[2:]).replace('.', '')
        if value == 0.0 and mantissa.strip('0'):
            return None  # underflow: ERANGE
        return -value if negative else value
    if not _DECIMAL.fullmatch(text):
        return None
    value = float(text.strip())
    mantissa = re.sub(r'[eE].*', '', text).strip().lstrip('+-').replace('.', '')
    if math.isinf(value) or (value == 0.0 and mantissa.strip('0')):
        return None  # overflow or underflow: ERANGE
    return value


def _mark(path: str, node: yaml.Node) -> str:
    return f'{path}:{node.start_mark.line + 1}'


def _type_name(value: Any) -> str:
    return {bool: 'bool', int: 'integer', float: 'double', str: 'string'}[type(value)]


def _value(node: yaml.Node, where: str, name: str) -> Any:
    """Return the parameter value of a scalar or sequence node, as rcl reads it."""
    if isinstance(node, yaml.ScalarNode):
        quoted = node.style in ("'", '"') or node.tag == _STR_TAG
        if not quoted and node.value == '':
            raise ConfigError(f'{where}: {name} has no value')
        return rcl_scalar(node.value, quoted)
    if isinstance(node, yaml.SequenceNode):
        items = []
        for item in node.value:
            if not isinstance(item, yaml.ScalarNode):
                raise ConfigError(
                    f'{where}: {name}: a list item must be a plain value, not a list or mapping')
            items.append(_value(item, where, name))
        if not items:
            raise ConfigError(f'{where}: {name}: an empty list [] has no type (rcl passes '
                              'it on as not set)')
        kinds = {_type_name(item) for item in items}
        if len(kinds) > 1:
            hint = (' (write 0.0, not 0, in a list of doubles)'
                    if kinds == {'integer', 'double'} else '')
            raise ConfigError(
                f'{where}: {name}: a list must not mix types, got {" and ".join(sorted(kinds))}'
                f'{hint}')
        return items
    raise ConfigError(f'{where}: {name}: unexpected {node.id}')


def _check_section_name(name: str, where: str) -> None:
    """Refuse a section name rcl refuses (rmw's rules for node names and namespaces).

    A token may also be ``*`` (one name) or ``**`` (any number of names), as rclpy matches.
    """
    tokens = name.lstrip('/').split('/')
    for token in tokens:
        if token in ('*', '**'):
            continue
        if not _NAME_TOKEN.fullmatch(token):
            raise ConfigError(
                f'{where}: section {name!r}: {token!r} is not a node or namespace name '
                '(letters, digits and _, not starting with a digit; * and ** as wildcards)')


def _parameters(mapping: yaml.MappingNode, path: str, section_name: str,
                section: dict[str, Assignment], prefix: str) -> None:
    for key, value in mapping.value:
        where = _mark(path, key)
        if not isinstance(key, yaml.ScalarNode) or key.value == '':
            raise ConfigError(f'{where}: a parameter name must be a plain, non-empty key')
        name = prefix + key.value
        if isinstance(value, yaml.MappingNode):
            _parameters(value, path, section_name, section, name + '.')  # a namespace
        else:
            where = _mark(path, value)
            section[name] = Assignment(_value(value, where, f'{section_name}: {name}'), where)


def _nodes(mapping: yaml.MappingNode, path: str, into: ParameterSet, names: list[str]) -> None:
    for key, value in mapping.value:
        where = _mark(path, key)
        if not isinstance(key, yaml.ScalarNode) or key.value == '':
            raise ConfigError(f'{where}: a node name must be a plain, non-empty key')
        if key.value != PARAMS_KEY and key.value.startswith('ros__'):
            raise ConfigError(f'{where}: {key.value!r}: did you mean {PARAMS_KEY}?')
        if key.value == PARAMS_KEY:
            if not names:
                raise ConfigError(f'{where}: {PARAMS_KEY} needs a node name above it')
            section_name = '/'.join(names)
            if not isinstance(value, yaml.MappingNode):
                raise ConfigError(
                    f'{where}: section {section_name!r}: {PARAMS_KEY} must be a mapping of '
                    'parameter names to values')
            _check_section_name(section_name, where)
            _parameters(value, path, section_name, into.section(section_name, where), '')
        elif isinstance(value, yaml.MappingNode):
            _nodes(value, path, into, names + [key.value])
        else:
            if names:
                hint = f'; parameters go under {"/".join(names)}: {PARAMS_KEY}:'
            else:
                hint = f'; a params file starts with node names: NODE: {PARAMS_KEY}: NAME: VALUE'
            raise ConfigError(f'{where}: {key.value!r} needs a mapping below it{hint}')


def _one_line_yaml_error(path: str, error: yaml.YAMLError) -> str:
    if isinstance(error, yaml.MarkedYAMLError) and error.problem_mark is not None:
        mark = error.problem_mark
        context = ''
        if error.context and error.context_mark is not None:
            context = f' ({error.context} at line {error.context_mark.line + 1})'
        return (f'{path}:{mark.line + 1}:{mark.column + 1}: malformed YAML: {error.problem}'
                f'{context}')
    return f'{path}: malformed YAML: {" ".join(str(error).split())}'


_parsed_files: dict[tuple[str, str], ParameterSet | ConfigError] = {}
"""What `read_params_file` parsed or refused, by (path as shown, text)."""


def read_params_file(path: str | Path, into: ParameterSet | None = None) -> ParameterSet:
    """Add the sections of a params file to `into` (a new set by default) and return it.

    The file is read every time (`read_input_file`: a regular file of at most 256 KiB) but
    parsed once per process for each text.

    Raises:
        ConfigError: The file cannot be read (it does not exist, is a FIFO, a device, a
            directory, too large), is not YAML, is beyond the YAML limits, or rcl would refuse
            it; the message is one line with the file name and, where known, the line.
    """
    into = ParameterSet() if into is None else into
    shown = shown_path(path)
    try:
        text = read_input_file(path, 'params file')
    except InputFileError as error:
        raise ConfigError(str(error)) from None
    key = (shown, text)
    parsed = _parsed_files.get(key)
    if parsed is None:
        try:
            parsed = _parse_params_text(text, shown)
        except ConfigError as error:
            parsed = error
        if len(_parsed_files) >= _PARSED_FILES_KEPT:
            del _parsed_files[next(iter(_parsed_files))]
        _parsed_files[key] = parsed
    if isinstance(parsed, ConfigError):
        raise ConfigError(str(parsed)) from None
    return parsed.merge_into(into)


def _parse_params_text(text: str, shown: str) -> ParameterSet:
    """Return the sections of a params file's text (`shown`: its name in messages)."""
    parameters = ParameterSet()
    try:
        documents = _compose(text, shown)
    except yaml.YAMLError as error:
        raise ConfigError(_one_line_yaml_error(shown, error)) from None
    for document in documents:
        if document is None:
            continue
        if not isinstance(document, yaml.MappingNode):
            raise ConfigError(
                f'{_mark(shown, document)}: a params file is a mapping of node names, each with '
                f'a {PARAMS_KEY} mapping')
        _nodes(document, shown, parameters, [])
    return parameters


def parse_override(rule: str, into: ParameterSet | None = None) -> ParameterSet:
    """Add one ``-p [node:]name:=value`` rule (the text after -p) to `into` and return it.

    The value is read as rcl reads it (a YAML scalar or a list of scalars); without a node
    prefix the rule goes to the ``/**`` section, as in rcl.

    Raises:
        ConfigError: The rule is not ``name:=value`` or rcl would refuse its value.
    """
    into = ParameterSet() if into is None else into
    origin = f'-p {rule}'
    target, separator, text = rule.partition(':=')
    if not separator or not target:
        raise ConfigError(f'{origin}: a parameter override is NAME:=VALUE')
    node, _, name = target.rpartition(':')
    if not name:
        raise ConfigError(f'{origin}: a parameter override is NAME:=VALUE')
    try:
        nodes = list(yaml.compose_all(text, Loader=_Loader))
    except _AliasFound:
        nodes = []  # refused below, as any value that is not one value or one list
    except YamlLimitError as error:
        raise ConfigError(f'{origin}: {error}') from None
    except yaml.YAMLError as error:
        message = _one_line_yaml_error('value', error)
        raise ConfigError(f'{origin}: {message}') from None
    if len(nodes) != 1 or nodes[0] is None or isinstance(nodes[0], yaml.MappingNode):
        raise ConfigError(f'{origin}: the value must be one value or one list of values')
    value = _value(nodes[0], origin, name)
    section = node or WILDCARD_SECTION
    _check_section_name(section, origin)
    into.section(section, origin)[name] = Assignment(value, origin)
    return into
