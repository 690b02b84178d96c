// The build's version strings, baked into records and reports.
#pragma once

namespace cvla {
const char* version();      // project version, e.g. "0.1.0"
const char* git_version();  // `git describe --dirty` of the source tree at build time
}  // namespace cvla
