# Run at every build (target cvla_git_version): writes OUT from IN with CVLA_GIT_VERSION set to
# `git describe` of SRC. configure_file leaves OUT untouched when nothing changed, so an unchanged
# tree rebuilds nothing, and a new commit or a dirty tree rebuilds this one file.
execute_process(COMMAND git describe --always --dirty --abbrev=12
  WORKING_DIRECTORY ${SRC} OUTPUT_VARIABLE CVLA_GIT_VERSION
  OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(NOT CVLA_GIT_VERSION)
  set(CVLA_GIT_VERSION "unknown")
endif()
configure_file(${IN} ${OUT} @ONLY)
