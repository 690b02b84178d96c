// The build's version strings, baked into records and reports.
#pragma once

namespace cvla {
const char* version();      // project version, e.g. "0.1.0"
const char* git_version();  // `git describe --dirty` of the source tree at build time
// The absolute source tree the binary was built from (CMake's CMAKE_SOURCE_DIR). Not __FILE__:
// a compiler launcher (ccache with base_dir) may make that relative to the build folder.
const char* source_dir();
}  // namespace cvla
