# Minimal SCons builder for the repository-local PlatformIO "native" platform.
# It compiles the project with the host's gcc/g++ and links a host executable
# ("program") that `pio test` runs directly. Flags come from platformio.ini
# (build_flags / build_src_flags); -l, -L, -fsanitize=... etc. are routed by
# PlatformIO's own ProcessFlags into LIBS / LINKFLAGS as usual.

from SCons.Script import AlwaysBuild, Default, DefaultEnvironment  # pylint: disable=import-error

env = DefaultEnvironment()

env.Replace(
    AR="ar",
    AS="as",
    CC="gcc",
    CXX="g++",
    GDB="gdb",
    OBJCOPY="objcopy",
    RANLIB="ranlib",
    SIZETOOL="size",
    SIZEPRINTCMD="$SIZETOOL $SOURCES",
    PROGSUFFIX="",
)

# Target: build the host executable
target_bin = env.BuildProgram()

# Target: print binary size
target_size = env.Alias("size", target_bin, env.VerboseAction("$SIZEPRINTCMD", "Calculating size $SOURCE"))
AlwaysBuild(target_size)

# Target: upload / exec -- run the program (native has nothing to upload)
target_exec = env.Alias("exec", target_bin, "$SOURCE")
AlwaysBuild(target_exec)
env.Alias("upload", target_exec)

Default([target_bin])
