// A path-tracking JSON scanner (json_scan.hpp): one recursive-descent pass,
// no document tree; keys are decoded only to compare them.
#include "io/json_scan.hpp"

#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <map>
#include <vector>

namespace ccr {
namespace {

namespace pb = google::protobuf;

/// A quoted string as written (escapes kept: a path stays one line) and as
/// decoded (UTF-8; a lone surrogate is encoded as is, which only has to
/// compare equal to itself).
struct JsonString {
  std::string written;
  std::string decoded;
};

void appendUtf8(uint32_t code_point, std::string* out) {
  if (code_point < 0x80) {
    *out += static_cast<char>(code_point);
  } else if (code_point < 0x800) {
    *out += static_cast<char>(0xC0 | (code_point >> 6));
    *out += static_cast<char>(0x80 | (code_point & 0x3F));
  } else if (code_point < 0x10000) {
    *out += static_cast<char>(0xE0 | (code_point >> 12));
    *out += static_cast<char>(0x80 | ((code_point >> 6) & 0x3F));
    *out += static_cast<char>(0x80 | (code_point & 0x3F));
  } else {
    *out += static_cast<char>(0xF0 | (code_point >> 18));
    *out += static_cast<char>(0x80 | ((code_point >> 12) & 0x3F));
    *out += static_cast<char>(0x80 | ((code_point >> 6) & 0x3F));
    *out += static_cast<char>(0x80 | (code_point & 0x3F));
  }
}

/// Fields whose JSON value must be a plain number (see scanJson).
bool wantsPlainNumber(const pb::FieldDescriptor* field) {
  if (!field) return false;
  switch (field->cpp_type()) {
    case pb::FieldDescriptor::CPPTYPE_INT32:
    case pb::FieldDescriptor::CPPTYPE_UINT32:
    case pb::FieldDescriptor::CPPTYPE_DOUBLE:
    case pb::FieldDescriptor::CPPTYPE_FLOAT:
      return true;
    default:
      return false;
  }
}

/// The field `key` names, by its proto name or its JSON name, as protobuf's
/// parser looks it up; null if none.
const pb::FieldDescriptor* fieldNamed(const pb::Descriptor& type, const std::string& key) {
  if (const pb::FieldDescriptor* field = type.FindFieldByName(key)) return field;
  for (int i = 0; i < type.field_count(); ++i)
    if (type.field(i)->json_name() == key) return type.field(i);
  return nullptr;
}

class JsonScan {
 public:
  JsonScan(const std::string& text, const pb::Descriptor* schema, const std::string& format)
      : text_(text), schema_(schema), format_(format) {}

  std::optional<FieldError> firstProblem() {
    skipSpace();
    if (value(0, schema_, nullptr)) {
      skipSpace();
      if (pos_ < text_.size()) syntaxError("unexpected text after the document");
    }
    return problem_;
  }

 private:
  // Protobuf's own recursion limit is 100; a document that deep is refused
  // by protobuf after this scan, so this bound only guards the stack.
  static constexpr int kMaxDepth = 200;

  std::string path() const {
    std::string out;
    for (const std::string& part : path_) out += (part[0] == '[' || out.empty()) ? part : "." + part;
    return out;
  }

  bool syntaxError(const std::string& what) {
    int line = 1, column = 1;
    for (size_t i = 0; i < pos_ && i < text_.size(); ++i) {
      if (text_[i] == '\n') {
        ++line;
        column = 1;
      } else {
        ++column;
      }
    }
    problem_ = FieldError{path(), "invalid JSON at line " + std::to_string(line) + ", column " +
                                      std::to_string(column) + ": " + what};
    return false;
  }

  bool refuse(const std::string& reason) {
    problem_ = FieldError{path(), reason};
    return false;
  }

  void skipSpace() {
    while (pos_ < text_.size() &&
           (text_[pos_] == ' ' || text_[pos_] == '\t' || text_[pos_] == '\n' || text_[pos_] == '\r'))
      ++pos_;
  }

  bool atEnd() const { return pos_ >= text_.size(); }
  char peek() const { return atEnd() ? '\0' : text_[pos_]; }

  /// One value. `type`: the message an object here is (null: unknown);
  /// `field`: the field this value (or, in an array, element) belongs to.
  bool value(int depth, const pb::Descriptor* type, const pb::FieldDescriptor* field) {
    if (depth > kMaxDepth) {
      path_.clear();  // a path of kMaxDepth indices would say nothing useful
      return syntaxError("nested deeper than " + std::to_string(kMaxDepth) + " levels");
    }
    if (atEnd()) return syntaxError("expected a value, found the end of the document");
    const char c = peek();
    if (c == '{') return object(depth, type);
    if (c == '[') return array(depth, type, field);
    if (c == '"') {
      JsonString s;
      if (!string(&s)) return false;
      if (wantsPlainNumber(field) && s.decoded != "NaN" && s.decoded != "Infinity" &&
          s.decoded != "-Infinity")
        return refuse("\"" + s.written + "\" is a string; write the number without quotes");
      return true;
    }
    if (c == '-' || std::isdigit(static_cast<unsigned char>(c))) return number();
    return literal();
  }

  bool object(int depth, const pb::Descriptor* type) {
    ++pos_;  // '{'
    skipSpace();
    if (peek() == '}') {
      ++pos_;
      return true;
    }
    // What identifies a key in this object -> the key as first written.
    std::map<std::string, std::string> seen;
    for (;;) {
      skipSpace();
      if (peek() != '"') return syntaxError("expected a quoted field name");
      JsonString key;
      if (!string(&key)) return false;
      skipSpace();
      if (peek() != ':') return syntaxError("expected ':' after the field name \"" + key.written + "\"");
      ++pos_;
      skipSpace();
      const pb::FieldDescriptor* field = type ? fieldNamed(*type, key.decoded) : nullptr;
      path_.push_back(key.written);
      // Protobuf refuses it too, but names the last unknown field of the
      // document, not the first.
      if (type && !field) return refuse("unknown field (not part of the " + format_ + ")");
      // A field by its number (either spelling); any other key by its text.
      const std::string identity = field ? "#" + std::to_string(field->number()) : "\"" + key.decoded;
      if (auto [it, inserted] = seen.emplace(identity, key.written); !inserted) {
        if (it->second == key.written) return refuse("duplicate key");
        return refuse("duplicate key (the same field as \"" + it->second + "\" earlier in this object)");
      }
      const pb::Descriptor* child = field && !field->is_map() ? field->message_type() : nullptr;
      if (!value(depth + 1, child, field)) return false;
      path_.pop_back();
      const After after = afterElement('}', "unterminated object, expected '}'", "expected ',' or '}'");
      if (after != kMore) return after == kClosed;
    }
  }

  enum After { kMore, kClosed, kBroken };
  /// After an object member or array element: a ',' and more to come, or
  /// the closing bracket (also after a trailing comma, as protobuf allows),
  /// else a syntax error.
  After afterElement(char close, const char* unterminated, const char* expected) {
    skipSpace();
    if (peek() == ',') {
      ++pos_;
      skipSpace();
      if (peek() != close) return kMore;
    }
    if (peek() == close) {
      ++pos_;
      return kClosed;
    }
    syntaxError(atEnd() ? unterminated : expected);
    return kBroken;
  }

  bool array(int depth, const pb::Descriptor* type, const pb::FieldDescriptor* field) {
    ++pos_;  // '['
    skipSpace();
    if (peek() == ']') {
      ++pos_;
      return true;
    }
    for (int index = 0;; ++index) {
      skipSpace();
      path_.push_back("[" + std::to_string(index) + "]");
      if (!value(depth + 1, type, field)) return false;
      path_.pop_back();
      const After after = afterElement(']', "unterminated array, expected ']'", "expected ',' or ']'");
      if (after != kMore) return after == kClosed;
    }
  }

  /// Four hex digits after "\u" at pos_ (which is at the 'u').
  bool hex4(size_t at, uint32_t* out) const {
    *out = 0;
    for (size_t i = 1; i <= 4; ++i) {
      if (at + i >= text_.size()) return false;
      const char h = text_[at + i];
      if (!std::isxdigit(static_cast<unsigned char>(h))) return false;
      *out = *out * 16 + static_cast<uint32_t>(std::isdigit(static_cast<unsigned char>(h))
                                                   ? h - '0'
                                                   : std::tolower(static_cast<unsigned char>(h)) - 'a' + 10);
    }
    return true;
  }

  bool string(JsonString* out) {
    ++pos_;  // opening quote
    while (!atEnd()) {
      const char c = text_[pos_];
      if (c == '"') {
        ++pos_;
        return true;
      }
      if (static_cast<unsigned char>(c) < 0x20) return syntaxError("control character inside a string");
      if (c != '\\') {
        out->written += c;
        out->decoded += c;
        ++pos_;
        continue;
      }
      ++pos_;
      if (atEnd()) break;
      const char e = text_[pos_];
      if (e == 'u') {
        uint32_t unit = 0;
        if (!hex4(pos_, &unit)) return syntaxError("bad \\u escape in a string");
        out->written += text_.substr(pos_ - 1, 6);
        pos_ += 5;
        // A high surrogate followed by an escaped low one is one code point.
        uint32_t low = 0;
        if (unit >= 0xD800 && unit < 0xDC00 && peek() == '\\' && pos_ + 1 < text_.size() &&
            text_[pos_ + 1] == 'u' && hex4(pos_ + 1, &low) && low >= 0xDC00 && low < 0xE000) {
          out->written += text_.substr(pos_, 6);
          pos_ += 6;
          unit = 0x10000 + ((unit - 0xD800) << 10) + (low - 0xDC00);
        }
        appendUtf8(unit, &out->decoded);
        continue;
      }
      static const std::string kSimpleEscapes = "\"\\/bfnrt", kDecoded = "\"\\/\b\f\n\r\t";
      const size_t simple = kSimpleEscapes.find(e);
      if (simple == std::string::npos) return syntaxError("bad escape in a string");
      out->written += text_.substr(pos_ - 1, 2);
      out->decoded += kDecoded[simple];
      ++pos_;
    }
    return syntaxError("unterminated string");
  }

  static bool isDigit(char c) { return std::isdigit(static_cast<unsigned char>(c)) != 0; }

  bool number() {
    const size_t start = pos_;
    if (peek() == '-') {
      ++pos_;
      if (std::isalpha(static_cast<unsigned char>(peek()))) {  // "-Infinity"
        pos_ = start;
        return literal();
      }
    }
    if (peek() == '0') {
      ++pos_;
    } else if (isDigit(peek())) {
      while (isDigit(peek())) ++pos_;
    } else {
      return syntaxError("bad number");
    }
    if (peek() == '.') {
      ++pos_;
      if (!isDigit(peek())) return syntaxError("bad number: no digit after '.'");
      while (isDigit(peek())) ++pos_;
    }
    if (peek() == 'e' || peek() == 'E') {
      ++pos_;
      if (peek() == '+' || peek() == '-') ++pos_;
      if (!isDigit(peek())) return syntaxError("bad number: no digit in the exponent");
      while (isDigit(peek())) ++pos_;
    }
    const std::string token = text_.substr(start, pos_ - start);
    if (std::isinf(std::strtod(token.c_str(), nullptr)))
      return refuse(token + " is beyond the range of a double (not a finite number)");
    return true;
  }

  /// true / false / null, or a bare word: NaN and Infinity (which Python's
  /// json.dump writes) are named as non-finite numbers.
  bool literal() {
    const size_t start = pos_;
    if (peek() == '-' || peek() == '+') ++pos_;
    while (!atEnd() && (std::isalnum(static_cast<unsigned char>(peek())) || peek() == '_' || peek() == '.'))
      ++pos_;
    const std::string token = text_.substr(start, pos_ - start);
    if (token == "true" || token == "false" || token == "null") return true;
    std::string word;
    for (char c : token)
      if (c != '-' && c != '+') word += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    if (word == "nan" || word == "infinity" || word == "inf")
      return refuse(token + " is not a finite number");
    pos_ = start;
    if (token.empty()) return syntaxError(std::string("unexpected character '") + peek() + "'");
    return syntaxError("unexpected word '" + token + "'");
  }

  const std::string& text_;
  const pb::Descriptor* schema_;
  const std::string& format_;
  size_t pos_ = 0;
  std::vector<std::string> path_;
  std::optional<FieldError> problem_;
};

}  // namespace

std::optional<FieldError> scanJson(const std::string& text, const pb::Descriptor* schema,
                                   const std::string& format) {
  return JsonScan(text, schema, format).firstProblem();
}

}  // namespace ccr
