#include "runtime/temp_file.h"

#include <catch2/catch.hpp>

#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <regex>
#include <stdexcept>
#include <system_error>

using tessera::runtime::TempFile;
using Naming = TempFile::Naming;

namespace {
std::filesystem::path scratch(const std::string& name) {
    auto dir = std::filesystem::temp_directory_path() / ("tessera_temp_file_" + name);
    std::filesystem::remove_all(dir);
    std::filesystem::create_directories(dir);
    return dir;
}
}  // namespace

TEST_CASE("temporary names are unpredictable, keep the extension, and never collide",
          "[runtime][temp_file]") {
    const auto dir = scratch("names");
    const std::string final_path = (dir / "frame.png").string();
    TempFile a(final_path, ".png", Naming::Named), b(final_path, ".png", Naming::Named);
    CHECK(a.path() != b.path());
    const std::regex form(".*/frame\\.tmp\\." + std::to_string(::getpid()) +
                          "\\.[0-9a-f]{16}\\.png");
    CHECK(std::regex_match(a.path(), form));
    CHECK(std::filesystem::exists(a.path()));
    CHECK(a.named());
    CHECK(a.fd() >= 0);
}

namespace {
std::size_t entries(const std::filesystem::path& dir) {
    return static_cast<std::size_t>(std::distance(std::filesystem::directory_iterator(dir),
                                                  std::filesystem::directory_iterator()));
}
}  // namespace

TEST_CASE("an unnamed temporary file has no name until commit, so nothing can be left of it",
          "[runtime][temp_file]") {
    const auto dir = scratch("unnamed");
    const std::string final_path = (dir / "frame.png").string();
    {
        TempFile t(final_path);  // Naming::Unnamed: O_TMPFILE where the file system has it
        if (t.named()) {
            WARN("no O_TMPFILE in " << dir << " (or TESSERA_NAMED_TEMP_FILES set): not tested");
            return;
        }
        t.write_all("abc", 3);
        CHECK(entries(dir) == 0);  // written, and still no directory entry
        CHECK_THROWS_AS(t.close(), std::logic_error);
    }
    CHECK(entries(dir) == 0);  // dropped uncommitted: gone with its descriptor
    std::ofstream(final_path) << "old";
    {
        TempFile t(final_path);
        t.write_all("new", 3);
        t.commit();  // linked under a temporary name, then renamed over the old file
        CHECK(t.named());
    }
    CHECK(entries(dir) == 1);
    std::ifstream in(final_path);
    std::string text;
    in >> text;
    CHECK(text == "new");
    std::filesystem::remove(final_path);
    {
        TempFile t(final_path);
        t.write_all("fresh", 5);
        t.commit();  // no final file: linked straight to its name
        CHECK(t.path() == final_path);
    }
    CHECK(entries(dir) == 1);
    std::ifstream again(final_path);
    again >> text;
    CHECK(text == "fresh");
}

TEST_CASE("an uncommitted temporary file is removed; a committed one replaces the final file",
          "[runtime][temp_file]") {
    const auto dir = scratch("commit");
    const std::string final_path = (dir / "stats.json").string();
    std::string left;
    {
        TempFile t(final_path, "", Naming::Named);
        left = t.path();
    }
    CHECK_FALSE(std::filesystem::exists(left));
    std::ofstream(final_path) << "old";
    {
        TempFile t(final_path, "", Naming::Named);
        REQUIRE(::write(t.fd(), "new", 3) == 3);
        t.commit();
        left = t.path();
    }
    CHECK_FALSE(std::filesystem::exists(left));
    std::ifstream in(final_path);
    std::string text;
    in >> text;
    CHECK(text == "new");
}

TEST_CASE("a temporary file takes the umask, and a missing directory is an error naming it",
          "[runtime][temp_file]") {
    const auto dir = scratch("mode");
    struct RestoreUmask {
        mode_t old;
        ~RestoreUmask() { ::umask(old); }
    } restore{::umask(027)};
    for (Naming naming : {Naming::Named, Naming::Unnamed}) {
        TempFile t((dir / "out.raw").string(), "", naming);
        struct stat info {};
        REQUIRE(::fstat(t.fd(), &info) == 0);
        CHECK((info.st_mode & 0777) == 0640);
        t.commit();
        REQUIRE(::stat((dir / "out.raw").c_str(), &info) == 0);
        CHECK((info.st_mode & 0777) == 0640);
    }
    CHECK_THROWS_MATCHES(TempFile((dir / "missing" / "out.raw").string()), std::system_error,
                         Catch::Predicate<std::system_error>([](const std::system_error& e) {
                             return std::string(e.what()).find("missing/out.raw") !=
                                    std::string::npos;
                         }));
}
