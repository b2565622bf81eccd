#include "core/experiment/yaml_fields.h"

#include <algorithm>
#include <sstream>

#include "absl/strings/str_split.h"
#include "yaml-cpp/eventhandler.h"
#include "yaml-cpp/parser.h"

namespace scfl::experiment::yaml_fields {
namespace {

bool IsIndex(std::string_view s) {
  if (s.empty() || s.size() > 9) return false;
  for (char c : s) {
    if (!absl::ascii_isdigit(c)) return false;
  }
  return true;
}

// Returns the child `seg` of a map or list node without modifying it (undefined when absent).
YAML::Node Child(const YAML::Node& n, const std::string& seg) {
  if (n.IsMap()) {
    for (auto it = n.begin(); it != n.end(); ++it) {
      if (it->first.IsScalar() && it->first.Scalar() == seg) return it->second;
    }
  } else if (n.IsSequence() && IsIndex(seg) && std::stoul(seg) < n.size()) {
    return n[std::stoul(seg)];
  }
  return YAML::Node(YAML::NodeType::Undefined);
}

// Counts documents and builds nothing (ParseYaml's bounded document count).
class IgnoreEvents final : public YAML::EventHandler {
 public:
  void OnDocumentStart(const YAML::Mark&) override {}
  void OnDocumentEnd() override {}
  void OnNull(const YAML::Mark&, YAML::anchor_t) override {}
  void OnAlias(const YAML::Mark&, YAML::anchor_t) override {}
  void OnScalar(const YAML::Mark&, const std::string&, YAML::anchor_t,
                const std::string&) override {}
  void OnSequenceStart(const YAML::Mark&, const std::string&, YAML::anchor_t,
                       YAML::EmitterStyle::value) override {}
  void OnSequenceEnd() override {}
  void OnMapStart(const YAML::Mark&, const std::string&, YAML::anchor_t,
                  YAML::EmitterStyle::value) override {}
  void OnMapEnd() override {}
};

}  // namespace

absl::StatusOr<YAML::Node> ParseYaml(std::string_view text) {
  try {
    // At most two documents are looked at: YAML::LoadAll never ends on some inputs (Debian's
    // yaml-cpp 0.7 yields an empty document forever for a stray ',' at the top level, growing
    // a vector until memory runs out; found by tests/fuzz/config_yaml_fuzz.cc).
    std::stringstream in{std::string(text)};
    YAML::Parser parser(in);
    IgnoreEvents ignore;
    int docs = 0;
    while (docs < 2 && parser.HandleNextDocument(ignore)) ++docs;
    if (docs > 1) {
      return absl::InvalidArgumentError(
          "the text holds 2 YAML documents or more (or a stray ',' at the top level); "
          "expected one");
    }
    return docs == 0 ? YAML::Node(YAML::NodeType::Null) : YAML::Load(std::string(text));
  } catch (const YAML::ParserException& e) {
    return absl::InvalidArgumentError(absl::StrCat("YAML syntax error at line ", e.mark.line + 1,
                                                   ", column ", e.mark.column + 1, ": ", e.msg));
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("YAML error: ", e.what()));
  }
}

absl::Status ApplyOverride(YAML::Node& root, const std::string& override,
                           const YAML::Node& defaults) {
  const size_t eq = override.find('=');
  const std::string key(absl::StripAsciiWhitespace(override.substr(0, std::min(eq, override.size()))));
  if (eq == std::string::npos || key.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("--set \"", override, "\": expected KEY=VALUE, e.g. training.epochs=5"));
  }
  const std::vector<std::string> segments = absl::StrSplit(key, '.');
  for (const std::string& s : segments) {
    if (s.empty()) {
      return absl::InvalidArgumentError(absl::StrCat("--set \"", override, "\": empty key segment"));
    }
  }
  const std::string text = override.substr(eq + 1);
  YAML::Node value;
  try {
    value = YAML::Load(text);
  } catch (const YAML::ParserException& e) {
    return Bad(key, absl::StrCat("the --set value \"", text, "\" is not valid YAML (", e.msg, ")"));
  }

  if (!root.IsDefined() || root.IsNull()) root = YAML::Node(YAML::NodeType::Map);
  YAML::Node cur = root;
  YAML::Node def = defaults;
  std::string path;
  for (size_t i = 0; i < segments.size(); ++i) {
    const std::string& seg = segments[i];
    const bool last = i + 1 == segments.size();
    const std::string where = path.empty() ? "(document)" : path;
    const YAML::Node next_def = Child(def, seg);
    if (cur.IsNull()) cur = YAML::Node(YAML::NodeType::Map);  // "training:" with no value
    YAML::Node child;
    if (cur.IsMap()) {
      if (last) {
        cur[seg] = value;
        return absl::OkStatus();
      }
      if (!Child(cur, seg).IsDefined()) {
        // A list the document lacks starts as its default; anything else as an empty map.
        cur[seg] = IsIndex(segments[i + 1]) && next_def.IsSequence()
                       ? YAML::Clone(next_def)
                       : YAML::Node(YAML::NodeType::Map);
      }
      child.reset(cur[seg]);
    } else if (cur.IsSequence()) {
      if (!IsIndex(seg)) {
        return Bad(where, absl::StrCat("is a list; \"", seg, "\" is not an index (--set ", key, ")"));
      }
      const size_t index = std::stoul(seg);
      if (index > cur.size()) {
        return Bad(JoinKey(path, seg),
                   absl::StrCat("no such entry: ", where, " has ", cur.size(),
                                " entries (index ", cur.size(), " appends one) (--set ", key, ")"));
      }
      if (last) {
        if (index == cur.size()) {
          cur.push_back(value);
        } else {
          cur[index] = value;
        }
        return absl::OkStatus();
      }
      if (index == cur.size()) cur.push_back(YAML::Node(YAML::NodeType::Map));
      child.reset(cur[index]);
    } else {
      return Bad(where, absl::StrCat("is a single value, not a map or a list (--set ", key, ")"));
    }
    cur.reset(child);
    def.reset(next_def);
    path = JoinKey(path, seg);
  }
  return absl::OkStatus();
}

}  // namespace scfl::experiment::yaml_fields
