"""The route viewer's server side: vector tiles, geometry for drawing, Turing-test sheets."""
