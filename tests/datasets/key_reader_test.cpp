// The strict key-path reader of JSON and YAML inputs (datasets/key_reader.hpp).
#include "trocar/datasets/key_reader.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <sstream>
#include <string>

#include "trocar/common/assert.hpp"

namespace trocar::datasets {
namespace {

std::string ErrorOf(const auto& f) {
  try {
    f();
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "(no error)";
}

// A random JSON tree of objects, arrays, integers, finite floats, booleans, null and plain strings.
nlohmann::json RandomTree(std::mt19937& rng, int depth) {
  std::uniform_int_distribution<int> kind(0, depth > 3 ? 5 : 7);
  std::uniform_int_distribution<int> len(0, 4);
  switch (kind(rng)) {
    case 0: return std::uniform_int_distribution<long long>(-1000000000000LL, 1000000000000LL)(rng);
    case 1: return std::uniform_real_distribution<double>(-1e6, 1e6)(rng) * std::pow(10.0, std::uniform_int_distribution<int>(-12, 12)(rng));
    case 2: return std::uniform_int_distribution<int>(0, 1)(rng) == 1;
    case 3: return nullptr;
    case 4:
    case 5: {
      static const std::string kChars = "abcXYZ019 _-./:,#'!?";
      std::string s;
      for (int i = 0, n = 1 + len(rng) * 3; i < n; ++i) s += kChars[std::uniform_int_distribution<std::size_t>(0, kChars.size() - 1)(rng)];
      return s;
    }
    case 6: {
      nlohmann::json a = nlohmann::json::array();
      for (int i = 0, n = len(rng); i < n; ++i) a.push_back(RandomTree(rng, depth + 1));
      return a;
    }
    default: {
      nlohmann::json o = nlohmann::json::object();
      for (int i = 0, n = len(rng); i < n; ++i) {
        std::ostringstream key;  // (not "k" + to_string(i): GCC 12's -Wrestrict false positive)
        key << "k" << i << "_" << rng() % 100;
        o[key.str()] = RandomTree(rng, depth + 1);
      }
      return o;
    }
  }
}

// Property (500 seeded documents): JSON text is YAML 1.2, and both readers give the same tree, so a
// file means the same whichever syntax it is written in.
TEST(KeyReader, JsonAndYamlReadTheSameTree) {
  std::mt19937 rng(20261217);
  for (int i = 0; i < 500; ++i) {
    nlohmann::json tree = nlohmann::json::object();
    tree["root"] = RandomTree(rng, 0);
    const std::string text = tree.dump();
    const InputDocument j = ParseJsonInput(text, "a.json");
    const InputDocument y = ParseYamlInput(text, "a.yaml");
    ASSERT_EQ(j.root, tree) << text;
    // Floats go through two decimal parsers (nlohmann's and strtod): equal to 1 ulp or exactly.
    ASSERT_EQ(y.root.dump(), j.root.dump()) << text;
  }
}

TEST(KeyReader, YamlPlainScalarsFollowTheCoreSchema) {
  const InputDocument d = ParseYamlInput(
      "i: 42\nneg: -7\nhex: 0x1F\noct: 0o17\nf: 2.5e-3\ndot: .5\ninf: -.inf\nnan: .nan\nt: True\nf2: FALSE\n"
      "n: ~\ne:\ns: hello world\nq: '42'\nyes: yes\nbig: 123456789012345678901234\n",
      "x.yaml");
  const nlohmann::json& r = d.root;
  EXPECT_EQ(r["i"], 42);
  EXPECT_TRUE(r["i"].is_number_integer());
  EXPECT_EQ(r["neg"], -7);
  EXPECT_EQ(r["hex"], 31);
  EXPECT_EQ(r["oct"], 15);
  EXPECT_DOUBLE_EQ(r["f"].get<double>(), 2.5e-3);
  EXPECT_DOUBLE_EQ(r["dot"].get<double>(), 0.5);
  EXPECT_TRUE(std::isinf(r["inf"].get<double>()) && r["inf"].get<double>() < 0);
  EXPECT_TRUE(std::isnan(r["nan"].get<double>()));
  EXPECT_EQ(r["t"], true);
  EXPECT_EQ(r["f2"], false);
  EXPECT_TRUE(r["n"].is_null());
  EXPECT_TRUE(r["e"].is_null());
  EXPECT_EQ(r["s"], "hello world");
  EXPECT_EQ(r["q"], "42");    // quoted: a string
  EXPECT_EQ(r["yes"], "yes");  // YAML 1.1's booleans are strings in 1.2
  EXPECT_TRUE(r["big"].is_number_float());
}

TEST(KeyReader, ErrorsNameTheFileTheKeyPathAndWhatWasFound) {
  const InputDocument d = ParseYamlInput(
      "a: {b: [1, 2.5, x, .nan, 3.0]}\nv: [1, 2]\ns: 5\nm: [1, 2]\nu: -3\nfar: [1e308, 0, 0]\n", "in.yaml");
  const KeyNode r(d);
  EXPECT_EQ(ErrorOf([&] { (void)r["a"]["b"].At(2).Number(); }), "in.yaml: a.b[2]: expected a number, got string \"x\"");
  EXPECT_EQ(ErrorOf([&] { (void)r["a"]["b"].At(3).Number(); }), "in.yaml: a.b[3]: expected a finite number, got nan");
  EXPECT_EQ(ErrorOf([&] { (void)r["a"]["b"].At(1).Integer(); }), "in.yaml: a.b[1]: expected an integer, got number 2.5");
  EXPECT_EQ(r["a"]["b"].At(4).Integer(), 3);
  EXPECT_EQ(ErrorOf([&] { (void)r["a"]["b"].At(9); }), "in.yaml: a.b: index 9 out of range (5 items)");
  EXPECT_EQ(ErrorOf([&] { (void)r["a"]["c"]; }), "in.yaml: a.c: missing");
  EXPECT_EQ(ErrorOf([&] { (void)r["v"].Vector3(); }), "in.yaml: v: expected [x, y, z], got array");
  EXPECT_EQ(ErrorOf([&] { (void)r["s"].String(); }), "in.yaml: s: expected a string, got number 5");
  EXPECT_EQ(ErrorOf([&] { (void)r["u"].Unsigned(); }), "in.yaml: u: expected a non-negative integer, got number -3");
  EXPECT_EQ(ErrorOf([&] { r.OnlyKeys({"a", "v", "s", "u", "far"}); }), "in.yaml: m: unknown key (allowed: a, v, s, u, far)");
  EXPECT_EQ(ErrorOf([&] { (void)r["far"].Vector3(10.0); }), "in.yaml: far: norm 1e+308 exceeds 10");
  EXPECT_EQ(ErrorOf([&] { r.Child("nope").Fail("missing (needed for x)"); }), "in.yaml: nope: missing (needed for x)");
  int i = 7;
  EXPECT_EQ(ErrorOf([&] { r.Get("s", &i); }), "(no error)");
  EXPECT_EQ(i, 5);
  r.Get("absent", &i);  // optional: the default stays
  EXPECT_EQ(i, 5);
}

TEST(KeyReader, BadDocumentsAreRefusedWithTheFileNamed) {
  EXPECT_NE(ErrorOf([] { (void)ParseYamlInput("a: 1\na: 2\n", "d.yaml"); }).find("d.yaml: a: line 2: key given twice"),
            std::string::npos);
  EXPECT_NE(ErrorOf([] { (void)ParseYamlInput("a: [1, 2\n", "t.yaml"); }).find("t.yaml: not valid YAML"), std::string::npos);
  EXPECT_NE(ErrorOf([] { (void)ParseJsonInput("{\"a\": 1,}", "t.json"); }).find("t.json: not valid JSON"), std::string::npos);
  std::string deep;
  for (int i = 0; i < 100; ++i) deep += "[";
  EXPECT_NE(ErrorOf([&] { (void)ParseYamlInput(deep + "1" + std::string(100, ']'), "deep.yaml"); }).find("nested deeper than 64"),
            std::string::npos);
  // 100,000 levels of JSON (a fuzzed scene that crashed the reader's caller): refused while parsing.
  const std::string very_deep = "{\"rcm\":" + std::string(100000, '[') + "0" + std::string(100000, ']') + "}";
  EXPECT_EQ(ErrorOf([&] { (void)ParseJsonInput(very_deep, "deep.json"); }), "deep.json: nested deeper than 64 levels");
  EXPECT_NO_THROW((void)ParseJsonInput(std::string(64, '[') + std::string(64, ']'), "ok.json"));
  EXPECT_NE(ErrorOf([] { (void)LoadJsonInput("/nonexistent/x.json"); }).find("/nonexistent/x.json: cannot open"),
            std::string::npos);
  EXPECT_NE(ErrorOf([] { (void)LoadYamlInput("/tmp"); }).find("/tmp: is a folder"), std::string::npos);
  // A device that never ends is refused after 64 MiB, not read until memory runs out.
  EXPECT_EQ(ErrorOf([] { (void)LoadJsonInput("/dev/zero"); }), "/dev/zero: larger than 64 MiB: not a trocar input file");
  EXPECT_EQ(ParseJsonInput("// the dVRK's files carry comments\n{\"a\": /* one */ 1}", "c.json").root["a"], 1);
}

TEST(KeyReader, PosesAreRigidRowMajorTransforms) {
  const InputDocument d = ParseJsonInput(
      "{\"T\": [0,-1,0,0.1, 1,0,0,0.2, 0,0,1,0.3, 0,0,0,1], \"bad\": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,1,1]}", "p.json");
  const Pose3 T = KeyNode(d)["T"].Pose();
  EXPECT_NEAR((T * Vec3(1, 0, 0) - Vec3(0.1, 1.2, 0.3)).norm(), 0.0, 1e-15);
  EXPECT_EQ(ErrorOf([&] { (void)KeyNode(d)["bad"].Pose(); }), "p.json: bad: the last row must be [0 0 0 1]");
}

// A library's ConfigError gets the file and key path of the node its parameters were read from.
TEST(KeyReader, CheckedGivesALibraryErrorTheFileContext) {
  const InputDocument d = ParseJsonInput("{\"params\": {\"rho\": -1}}", "scene.json");
  const KeyNode p = KeyNode(d)["params"];
  const double rho = p["rho"].Number();
  EXPECT_EQ(ErrorOf([&] { p.Checked([&] { TROCAR_PARAM_UNLESS(rho > 0.0, "DsParams.reactivity_rho", rho, "must be > 0"); }); }),
            "scene.json: params: DsParams.reactivity_rho = -1: must be > 0");
  EXPECT_EQ(p.Checked([] { return 3; }), 3);
}

}  // namespace
}  // namespace trocar::datasets
