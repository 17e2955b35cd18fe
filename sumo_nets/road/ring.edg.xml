<edges>
    <edge id="e0" from="n0" to="n1" numLanes="1" speed="50.0" length="5100.0"/>
</edges>
