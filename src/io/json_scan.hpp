// The first look at a JSON case document (or ccrd's config file), before
// protobuf's parser: what that parser does not check or does not name.
// Private to the library (src/) and ccrd.
#pragma once

#include <google/protobuf/descriptor.h>

#include <optional>
#include <string>

#include "ccr/case.hpp"

namespace ccr {

/// The first problem of `text` in document order, named by the path of the
/// value being read (e.g. "robots[0].actuation.insertion_mm"), or nullopt:
/// - a syntax error, with line and column (RFC 8259 JSON plus the trailing
///   commas protobuf tolerates; not protobuf's single quotes or bare keys);
/// - a number beyond double range, or a bare NaN / Infinity;
/// - a key given twice in one object: protobuf would keep the last silently.
///   Keys are compared after decoding their escapes ("a" and "\u0061" are
///   one key), and with `schema` a field's two spellings (proto name and
///   JSON name, "insertion_mm" / "insertionMm") are one key too;
/// - with `schema` (the message the document is): a key that is no field of
///   its message ("unknown field (not part of the `format`)"; protobuf
///   refuses it too, but names the last one);
/// - with `schema`: a number written as a
///   string ("100", "0x64": protobuf would read both) where a 32-bit integer
///   or a floating-point field is. "NaN" / "Infinity" strings are left to the
///   caller's finiteness check, 64-bit integers may be strings (protobuf
///   prints them so).
std::optional<FieldError> scanJson(const std::string& text,
                                   const google::protobuf::Descriptor* schema = nullptr,
                                   const std::string& format = "case format");

}  // namespace ccr
